"""The `mirage` command line: the parser in main.py, one module per group of commands.

Each command imports its code (Drake, torch, OpenCV) when it runs, not when the parser is
built, so `mirage --help` answers at once: function-local imports here need no other reason.
"""
