#!/usr/bin/env python3
"""Train an SB3 policy on a tightpack env id (same as ``tightpack train``).

    python policies/train.py --env tightpack/PackMotion-v0 --algo ppo --seed 0

Hyperparameters: ``policies/hyperparams/<algo>.yaml`` (one section per env
id); TensorBoard logs, checkpoints, the evaluation callback's best model and
the final model go to ``runs/<env>_<algo>_seed<seed>/``.
"""

from __future__ import annotations

import sys

from tightpack.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
