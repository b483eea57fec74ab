import sys

from slabfit.cli import main

sys.exit(main())
