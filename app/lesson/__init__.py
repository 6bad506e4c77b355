"""Lessons: the file format (format.py) and the player that runs a chapter on the loop (player.py)."""
