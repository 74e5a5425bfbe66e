"""``python -m streamrec``: the command line, as the ``streamrec`` script."""

from streamrec.cli import main

raise SystemExit(main())
