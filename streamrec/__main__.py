"""``python -m streamrec``: the command line, as the ``streamrec`` script."""

from .cli import main

raise SystemExit(main())
