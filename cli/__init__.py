"""The ``ss2d`` command line: ``main`` (the parser and the one error boundary) and one module per
subcommand in ``commands/``. It calls the flows (``flows/``) and the library; it holds no logic
of its own beyond parsing, printing and rendering."""
