"""The ``raytrace`` command line: main.py (the parser and ``main``, the console script), common.py
(the flags and overrides the commands share), one module per command. Nothing in the library
imports this package."""
