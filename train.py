#!/usr/bin/env python
"""Fit and evaluate: ``python train.py [--config configs/default.yaml] [key=value ...]``."""

import logging
import os
import sys

from rgbdpose.cli import train_main

if __name__ == "__main__":
    code = train_main()
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        # Under torchrun every result is written and the process group destroyed by now. Leave
        # without the interpreter's teardown: gloo's worker threads can still hold objects whose
        # destruction needs the GIL while the interpreter is being finalised, which aborts the
        # process (SIGABRT) after a finished run (pytorch/pytorch#179291 describes the mechanism).
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code or 0)
    sys.exit(code)
