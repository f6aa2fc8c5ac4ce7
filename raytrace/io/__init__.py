"""Images in and out, usable from every layer (it imports only config and errors): images.py
(OpenImageIO, OutputSettings), atomic.py, previews.py (sheet, GIF, video), progress.py, compare.py
(image comparison) and report.py (the HTML page of failed comparisons)."""
