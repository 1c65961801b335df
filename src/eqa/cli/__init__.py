"""The ``eqa`` command line: thin clients of the public functions."""
