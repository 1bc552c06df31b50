"""A secured mesh in one command: ``agora secure init`` (docs/deploying-securely.md;
docs/architecture.md, the trust model).

- :mod:`.pki`: the certificate authority and the router's server certificate.
- :mod:`.acl`: who may do what, derived from the key space (agents/runtime/keys.py).
- :mod:`.configs`: the router's and each actor's Zenoh configuration.
- :mod:`.init`: the command writing all of it into one folder.
"""
