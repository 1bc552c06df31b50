"""The Map Aggregator's rules (3.2.2): what it pays, what it refuses, who is told of changes.

A 168x168-cell environment: 4x4 local maps of 84 cells on a 28-cell grid.
Grids are written as ASCII: '.' free, '#' occupied, '?' unmapped.
"""

from __future__ import annotations

import numpy as np
import pytest

from agora.agents.aggregator.store import MapStore
from agora.robot_core.cells import MAX_LEVEL, UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.rle import compress
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, ScanRecord

GEOMETRY = MapGeometry(env_cells=168)
ECONOMY = Economy(km=1.5, emax=40.0)
SIDE = GEOMETRY.local_cells


def store() -> MapStore:
    return MapStore(geometry=GEOMETRY, economy=ECONOMY)


def patch(text: str, *, error: float) -> np.ndarray:
    """The ASCII grid as cells captured with error [cells^2]."""
    rows = [row.strip() for row in text.strip().splitlines()]
    chars = np.array([list(row) for row in rows])
    cells = encode_cells(chars == "#", error, error_scale=ECONOMY.emax)
    return np.where(chars == "?", UNMAPPED, cells).astype(np.uint8)


def local(text: str, *, error: float, at: tuple[int, int] = (0, 0)) -> np.ndarray:
    """A whole local map: the ASCII grid with its top-left cell at local (col, row) = at."""
    cells = np.full((SIDE, SIDE), UNMAPPED, dtype=np.uint8)
    small = patch(text, error=error)
    col, row = at
    cells[row:row + small.shape[0], col:col + small.shape[1]] = small
    return cells


def submission(rid: str, seq: int, index: tuple[int, int], cells: np.ndarray, *, error: float,
               rle: bytes | None = None) -> LocalMapSubmission:
    scan = ScanRecord(scan_id=100 * seq + 1, pose=PoseData(x_m=1.0, y_m=1.0, theta_rad=0.0), error_cells2=error)
    return LocalMapSubmission(rid=rid, seq=seq, index=index, cells_rle=compress(cells) if rle is None else rle,
                              scans=[scan])


def paid(n_cells: int, error: float) -> float:
    """km·n·(1 − e/emax), with e as the cells carry it: level/126·emax."""
    level = round(error / ECONOMY.emax * MAX_LEVEL)
    carried = level / MAX_LEVEL * ECONOMY.emax
    return ECONOMY.km * n_cells * (1 - carried / ECONOMY.emax)


def global_area(index: tuple[int, int]) -> np.ndarray:
    ox, oy = GEOMETRY.origin_cells(index)
    return (ox, oy, ox + SIDE, oy + SIDE)


ROOM = """
#######
#.....#
#..#..#
#.....#
###.###
"""  # 35 mapped cells: 20 occupied, 15 free
ROOM_CELLS = 35


# ---------------------------------------------------------------- revenue


def test_first_submission_pays_for_every_mapped_cell():
    s = store()
    cells = local(ROOM, error=10.0, at=(5, 3))
    receipt = s.submit(submission("r1", 0, (1, 2), cells, error=10.0), tick=4)

    assert receipt.status == "accepted" and receipt.tick == 4
    assert receipt.cells_accepted == ROOM_CELLS
    assert paid(ROOM_CELLS, 10.0) != pytest.approx(ECONOMY.km * ROOM_CELLS * (1 - 10.0 / ECONOMY.emax))
    assert receipt.revenue == pytest.approx(paid(ROOM_CELLS, 10.0), rel=1e-12)
    assert s.revenue == {"r1": receipt.revenue}
    # index (1, 2) is i=1 along x, j=2 along y: its corner is global cell (28, 56)
    np.testing.assert_array_equal(s.area(28 + 5, 56 + 3, 28 + 12, 56 + 8), patch(ROOM, error=10.0))
    assert s.scans == submission("r1", 0, (1, 2), cells, error=10.0).scans


def test_unmapped_cells_are_not_paid_for():
    s = store()
    cells = local("""
    ..??
    ?#??
    """, error=0.0)
    receipt = s.submit(submission("r1", 0, (0, 0), cells, error=0.0))
    assert receipt.cells_accepted == 3 and receipt.revenue == pytest.approx(3 * ECONOMY.km)


@pytest.mark.parametrize("error", [10.0, 25.0])
def test_the_same_cells_again_at_equal_or_higher_error_pay_nothing(error):
    s = store()
    s.submit(submission("r1", 0, (1, 1), local(ROOM, error=10.0), error=10.0))
    before = s.map_sha256()
    receipt = s.submit(submission("r2", 0, (1, 1), local(ROOM, error=error), error=error))
    assert (receipt.status, receipt.cells_accepted, receipt.revenue) == ("accepted", 0, 0.0)
    assert s.revenue["r2"] == 0.0
    assert s.map_sha256() == before


def test_lower_error_pays_for_the_improved_cells_only():
    s = store()
    left = local("""
    ....
    .##.
    """, error=2.0)
    both = local("""
    ........
    .##..##.
    """, error=10.0)
    # r1 maps the left half well; r2 maps both halves worse: only the right half is news.
    s.submit(submission("r1", 0, (2, 0), left, error=2.0))
    r2 = s.submit(submission("r2", 0, (2, 0), both, error=10.0))
    assert r2.cells_accepted == 8 and r2.revenue == pytest.approx(paid(8, 10.0), rel=1e-12)
    # r3 maps both halves better than r2, worse than r1: it improves the right half only.
    r3 = s.submit(submission("r3", 0, (2, 0), local("""
    ........
    .##..##.
    """, error=5.0), error=5.0))
    assert r3.cells_accepted == 8 and r3.revenue == pytest.approx(paid(8, 5.0), rel=1e-12)

    kept = s.area(56, 0, 64, 2)
    np.testing.assert_array_equal(kept[:, :4], patch("....\n.##.", error=2.0))
    np.testing.assert_array_equal(kept[:, 4:], patch("....\n.##.", error=5.0))
    assert s.revenue == pytest.approx({"r1": paid(8, 2.0), "r2": paid(8, 10.0), "r3": paid(8, 5.0)})


def test_cells_at_emax_are_accepted_but_earn_nothing():
    s = store()
    receipt = s.submit(submission("r1", 0, (0, 0), local(ROOM, error=ECONOMY.emax), error=ECONOMY.emax))
    assert (receipt.status, receipt.cells_accepted) == ("accepted", ROOM_CELLS)
    assert receipt.revenue == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------- refusals


REFUSALS = {
    "above emax": (lambda: submission("r9", 0, (1, 1), local(ROOM, error=39.0), error=ECONOMY.emax + 0.5), "emax"),
    "index past the grid": (lambda: submission("r9", 0, (4, 0), local(ROOM, error=1.0), error=1.0), "outside"),
    "negative index": (lambda: submission("r9", 0, (0, -1), local(ROOM, error=1.0), error=1.0), "outside"),
    "odd-length rle": (lambda: submission("r9", 0, (1, 1), local(ROOM, error=1.0), error=1.0,
                                          rle=compress(local(ROOM, error=1.0))[:-1]), "cells_rle"),
    "zero run count": (lambda: submission("r9", 0, (1, 1), local(ROOM, error=1.0), error=1.0,
                                          rle=b"\x00\x80" + compress(local(ROOM, error=1.0))), "cells_rle"),
    "rle of the wrong size": (lambda: submission("r9", 0, (1, 1), local(ROOM, error=1.0), error=1.0,
                                                 rle=compress(np.full((80, 80), 130, dtype=np.uint8))),
                              "cells_rle"),
}


@pytest.mark.parametrize("case", REFUSALS)
def test_refused_submissions_change_nothing(case):
    make, reason_mentions = REFUSALS[case]
    s = store()
    s.register("r2")
    s.submit(submission("r1", 0, (1, 1), local(ROOM, error=20.0, at=(30, 30)), error=20.0))
    s.sync("r2", (1, 1))  # r2 is up to date
    before = (s.map_sha256(), dict(s.revenue), list(s.scans), {i: s.local_map(i).copy() for i in [(1, 1), (2, 2)]})

    receipt = s.submit(make())

    assert receipt.status == "refused" and reason_mentions in receipt.reason
    assert (receipt.revenue, receipt.cells_accepted) == (0.0, 0)
    after = (s.map_sha256(), dict(s.revenue), list(s.scans))
    assert after == before[:3] and "r9" not in s.revenue
    for index, cells in before[3].items():
        np.testing.assert_array_equal(s.local_map(index), cells)
    assert s.sync("r2", (1, 1)) == (False, None)
    assert s.counts["refused"] == 1 and s.counts["accepted"] == 1


# ---------------------------------------------------------------- idempotence


def test_a_resend_gets_the_original_receipt_and_is_never_paid_twice():
    s = store()
    first = s.submit(submission("r1", 7, (0, 0), local(ROOM, error=10.0), error=10.0), tick=3)
    # Same (rid, seq), even with other content and at a later tick: the first answer stands.
    other = local(ROOM, error=1.0, at=(40, 40))
    again = s.submit(submission("r1", 7, (0, 0), other, error=1.0), tick=9)
    assert again == first and again.tick == 3
    assert s.revenue == {"r1": first.revenue}
    assert s.counts == {"submissions": 1, "accepted": 1, "refused": 0, "duplicates": 1}
    assert np.all(s.area(40, 40, 47, 45) == UNMAPPED)
    # A new sequence number is a new submission.
    fresh = s.submit(submission("r1", 8, (0, 0), other, error=1.0))
    assert fresh.cells_accepted == ROOM_CELLS and s.revenue["r1"] == pytest.approx(first.revenue + fresh.revenue)


def test_a_refusal_is_not_kept_so_a_resend_is_judged_afresh():
    s = store()
    first = s.submit(submission("r1", 0, (5, 5), local(ROOM, error=1.0), error=1.0))
    assert first.status == "refused" and s.receipts == {}  # garbage leaves nothing behind
    again = s.submit(submission("r1", 0, (5, 5), local(ROOM, error=1.0), error=1.0))
    assert again == first and s.revenue == {}
    # Refused garbage under a (rid, seq) does not claim it: the real submission is bought.
    real = s.submit(submission("r1", 0, (1, 1), local(ROOM, error=1.0), error=1.0))
    assert real.status == "accepted" and real.cells_accepted == ROOM_CELLS
    assert s.counts == {"submissions": 3, "accepted": 1, "refused": 2, "duplicates": 0}


# ---------------------------------------------------------------- sync


def test_others_submissions_make_an_overlapping_local_map_stale_once():
    s = store()
    for rid in ("r1", "r2"):
        s.register(rid)
    s.submit(submission("r1", 0, (1, 1), local(ROOM, error=5.0, at=(10, 20)), error=5.0))
    # ROOM is 7 wide and 5 high; local (10, 20) of map (1, 1) is global (38, 48).
    assert s.sync("r2", (1, 1)) == (True, (38, 48, 45, 53))
    assert s.sync("r2", (1, 1)) == (False, None)
    assert s.sync("r1", (1, 1)) == (False, None)  # its own data is no news to r1


def test_stale_box_spans_every_change_since_the_last_sync():
    s = store()
    s.register("r2")
    s.submit(submission("r1", 0, (0, 0), local("..", error=5.0, at=(3, 4)), error=5.0))
    s.submit(submission("r1", 1, (2, 2), local("#", error=5.0, at=(80, 70)), error=5.0))
    assert s.sync("r2", (1, 1)) == (True, (3, 4, 56 + 81, 56 + 71))


def test_a_submission_that_improves_nothing_makes_no_one_stale():
    s = store()
    s.register("r2")
    s.submit(submission("r1", 0, (1, 1), local(ROOM, error=5.0), error=5.0))
    s.sync("r2", (1, 1))
    s.submit(submission("r3", 0, (1, 1), local(ROOM, error=30.0), error=30.0))
    assert s.sync("r2", (1, 1)) == (False, None)


def test_a_distant_change_does_not_make_a_local_map_stale_but_is_remembered():
    s = store()
    s.register("r3")
    s.submit(submission("r1", 0, (0, 0), local(ROOM, error=5.0, at=(70, 70)), error=5.0))  # global 70..77
    stale, _ = s.sync("r3", (3, 3))  # covers 84..168: touches nothing of it
    assert not stale
    assert s.sync("r3", (2, 2)) == (True, (70, 70, 77, 75))  # it moves over the change


def test_a_robot_joining_late_is_told_of_everything_mapped():
    s = store()
    s.submit(submission("r1", 0, (0, 0), local("#", error=5.0, at=(2, 3)), error=5.0))
    s.submit(submission("r1", 1, (3, 3), local("#", error=5.0, at=(83, 83)), error=5.0))
    assert s.sync("r2", (1, 1)) == (True, (2, 3, 168, 168))


# ---------------------------------------------------------------- reads


def test_local_maps_show_accepted_cells_and_neighbours_share_them():
    s = store()
    cells = local(ROOM, error=5.0, at=(60, 40))  # global (88..95, 68..73) of map (1, 1)
    s.submit(submission("r1", 0, (1, 1), cells, error=5.0))
    np.testing.assert_array_equal(s.local_map((1, 1)), cells)
    room = patch(ROOM, error=5.0)
    np.testing.assert_array_equal(s.local_map((2, 1))[40:45, 32:39], room)  # origin (56, 28)
    np.testing.assert_array_equal(s.local_map((3, 2))[12:17, 4:11], room)  # origin (84, 56)
    assert np.all(s.local_map((0, 0)) == UNMAPPED)  # covers x < 84: misses the room
    # Every local map agrees with the global grid, after several overlapping submissions.
    s.submit(submission("r2", 0, (2, 2), local(ROOM, error=2.0, at=(30, 10)), error=2.0))
    s.submit(submission("r3", 0, (0, 1), local(ROOM, error=9.0, at=(77, 0)), error=9.0))
    for i in range(GEOMETRY.maps_per_axis):
        for j in range(GEOMETRY.maps_per_axis):
            np.testing.assert_array_equal(s.local_map((i, j)), s.area(*global_area((i, j))), err_msg=f"{(i, j)}")


def test_reads_are_copies():
    s = store()
    s.submit(submission("r1", 0, (1, 1), local(ROOM, error=5.0), error=5.0))
    before = s.map_sha256()
    s.local_map((1, 1))[:] = 0
    s.area(0, 0, 168, 168)[:] = 0
    assert s.map_sha256() == before
    assert s.local_map((1, 1))[0, 0] == patch(ROOM, error=5.0)[0, 0]


@pytest.mark.parametrize("box", [(0, 0, 169, 10), (-1, 0, 5, 5), (0, -3, 5, 5), (5, 5, 5, 6), (10, 0, 5, 5),
                                 (168, 0, 169, 1)])
def test_area_outside_the_map_is_an_error(box):
    with pytest.raises(ValueError, match="outside"):
        store().area(*box)


def test_whole_map_area_starts_unmapped():
    cells = store().area(0, 0, 168, 168)
    assert cells.shape == (168, 168) and cells.dtype == np.uint8 and np.all(cells == UNMAPPED)


def test_target_stats_give_the_mapped_fraction_of_each_target():
    s = store()
    # Target (ti=0, tj=0) fully mapped, free and occupied alike; target (1, 0) mapped in 7 of 14 columns.
    block = "\n".join(["......#......#" + "#......"] * 14)
    s.submit(submission("r1", 0, (1, 1), local(block, error=5.0), error=5.0))
    stats = s.target_stats((1, 1))
    expected = np.zeros((6, 6), dtype=np.float32)
    expected[0, 0], expected[0, 1] = 1.0, 0.5  # indexed [tj, ti]
    np.testing.assert_array_equal(stats, expected)
    assert stats.dtype == np.float32
    # Map (0, 0) sees the same cells as its targets (2, 2) and (3, 2).
    assert s.target_stats((0, 0))[2, 2] == 1.0 and s.target_stats((0, 0))[2, 3] == 0.5
    assert s.target_stats((3, 3)).sum() == 0.0
