#!/usr/bin/env python3
"""The canonical-forms benchmark (Pickup et al. 2018): ``python bench/run.py --device cpu``.

The logic lives in the package ``bench/benchmark/`` (data sets, cache, forms,
frameworks, tables, the paper's figures, index); ``--help`` lists the options.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark import main  # noqa: E402  (bench/benchmark/)

if __name__ == "__main__":
    sys.exit(main())
