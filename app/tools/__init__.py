"""Tools around the sessions: the paper's experiments, the benchmarks, the figures."""
