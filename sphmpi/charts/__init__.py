"""``sphmpi chart KIND``: figures drawn from result cubes and run directories.

Every module here with NAME, HELP, add_arguments and run is one chart kind
(see :mod:`sphmpi.plugins`). Charts write a PNG and, beside it, the plotted
numbers (``.csv``/``.nc``) so that a figure is never the only copy of a result.
"""
