import sys

from fdid.bench.run import main

sys.exit(main())
