import sys

from fgposer.cli import main

sys.exit(main())
