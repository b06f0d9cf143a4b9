import sys

from coexist.cli import main

sys.exit(main())
