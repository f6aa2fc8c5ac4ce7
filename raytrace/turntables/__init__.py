"""Turntables: orbit.py (settings, the orbit, the frames) and folder.py (the resumable folder of
frames, sheet, GIF and video, rendered by a frame runner it is given)."""
