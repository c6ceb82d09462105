"""Controllers for the fip HIL rig in Python, over iceoryx2 (docs/protocol.md)."""
