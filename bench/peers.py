#!/usr/bin/env python3
"""The soap-bin scene in PyBullet and MuJoCo: ``tightpack.peers`` (kept here
so that ``python bench/peers.py ...`` keeps working)."""

import sys

from tightpack.peers import main

if __name__ == "__main__":
    sys.exit(main())
