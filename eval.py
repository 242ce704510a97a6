#!/usr/bin/env python
"""Re-evaluate a finished run: ``python eval.py --run DIR [key=value ...]``."""

import sys

from rgbdpose.cli import eval_main

if __name__ == "__main__":
    sys.exit(eval_main())
