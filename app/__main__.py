import sys

from panocomp.app.cli import main

sys.exit(main())
