import sys

from sb3_mafcoa.cli import main

sys.exit(main())
