"""The pure evaluation path as it was before issue 28's speed-ups, kept verbatim.

Used only by the same-answers tests (tests/robot_core/test_same_answers.py) and
the benches that print the old figure beside the new (bench/profit_offload.py):
where a speed-up keeps the algorithm, the new code must answer every recorded
request exactly as this one does. Not imported by any actor.
"""
