"""``sphmpi study KIND``: method studies run through the campaign runner.

Every module here with NAME, HELP, add_arguments and run is one study kind
(see :mod:`sphmpi.plugins`).
"""
