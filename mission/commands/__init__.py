"""One module per `mission` sub-command, each with ``add_parser(subparsers)`` and ``run(args)``."""
