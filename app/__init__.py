"""Everything that runs: the simulation (``sim``), control loops in real time (``runtime``),
the registry and server composition (``service``), the HTTP API (``web``), the browser
console (``console``), experiments and benchmarks (``tools``) and the command line (``cli``).

Dependencies point one way: web, console -> service -> runtime -> sim -> robots -> controller.
"""
