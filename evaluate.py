#!/usr/bin/env python
"""``python evaluate.py --help``: the evaluation CLI (``mrcov_cli/evaluate.py``, also ``mrcov-evaluate``)."""

import sys

from mrcov_cli.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
