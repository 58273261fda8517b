"""The interactive floor: tiles, master circuits, and the scan-latency model."""
