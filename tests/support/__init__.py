"""Helpers shared by the test packages: waiting, deployment texts, roomsense child processes, scripted objects."""
