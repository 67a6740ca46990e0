"""The `inhand` command line: one module per verb (``add_arguments`` and ``run``)."""
