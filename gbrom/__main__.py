"""``python -m gbrom ...``: the command-line interface (:mod:`gbrom.cli`)."""

from .cli import main

if __name__ == "__main__":
    main()
