"""One module per subcommand: ``add_parser(subparsers)`` and ``run(args) -> int``, which parses and checks the
options, calls the library (or the command's session in ``cli/sessions/``) and prints. The ``_``-prefixed modules
hold what several commands share (option parsing, output checks, printing); no command imports another."""
