"""Make `dip_train` importable when pytest runs from the repo root or from training/."""

import os
import sys

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))
