"""The project pipeline: which stage runs, on which inputs, under which cache key (Qt-free)."""
