"""Benchmarks (``inhand bench <part>``): one module per part, ``run(args)`` returns a flat dict of
named figures whose keys carry their unit."""
