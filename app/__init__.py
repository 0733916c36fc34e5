"""User interfaces: the `panocomp` command line (cli.py) and, later, the Qt editor."""
