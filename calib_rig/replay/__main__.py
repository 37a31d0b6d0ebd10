"""``python -m calib_rig.replay BAG --out DIR``: the command line (cli.main), its exit status the process's."""

from __future__ import annotations

import sys

from calib_rig.replay.cli import main

if __name__ == '__main__':   # imported (the platform test imports every module), it must not run
    sys.exit(main())
