"""``python -m torch_hyper``: the same command line as the ``torch-hyper`` script."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
