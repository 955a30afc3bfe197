import sys

from ebo_bench.cli import main

sys.exit(main())
