"""Sub-commands of the ``trav-env`` command line.

Each module here defines ``add_arguments(parser)`` and ``run(args) -> int``;
its docstring's first line is the command's help.
"""
