"""`python -m sim_bridge ...` = `quadinv-mav sim ...`."""

import sys

from quadinv_mav.cli.main import main

sys.exit(main(["sim", *sys.argv[1:]]))
