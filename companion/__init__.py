"""companion: Frenet-frame trajectory prediction and ground-proximity warning.

The numeric core (``estimation``, ``geometry``, ``prediction``, ``terrain`` and
``pipeline``) takes arrays and returns arrays; ``link`` and ``service`` are the
thin shell that talks MAVLink, reads the config and runs the daemon.
"""

__version__ = "0.1.0"
