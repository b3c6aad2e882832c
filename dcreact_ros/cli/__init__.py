"""The ``dcreact`` command line: one module per sub-command, each with ``register(subparsers)``."""
