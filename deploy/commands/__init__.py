"""One module per ``tfa`` command; see ``deploy/cli.py`` for the contract of each."""
