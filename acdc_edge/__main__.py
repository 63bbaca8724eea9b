import sys

from acdc_edge.cli import main

sys.exit(main())
