import sys

from m3pdsl.cli import main

sys.exit(main())
