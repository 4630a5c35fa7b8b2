"""The ``egress`` command line: the top floor. One module per subcommand, each with
``add_subparser(sub)`` (its arguments) and ``run_command(args) -> exit status``; :mod:`.main`
builds the parser from them and dispatches. Nothing outside this package imports it (tests aside).
"""
