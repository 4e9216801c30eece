"""``python -m cgi_infer`` runs the ``cgi`` command line."""

import sys

from cgi_infer.cli.main import main

sys.exit(main())
