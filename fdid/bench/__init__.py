"""The loopback chain and its measurements: the simulated vehicle in real time → UDP → ``fdid run``
→ a ground-station listener. ``firmware-sim demo`` flies it once; ``python -m fdid.bench``
(``make bench``) flies it many times and measures latency, accuracy, CPU, memory and start-up.

Development tooling: it needs the simulator (``firmware_sim``, the ``sim`` extra), which the
daemon itself never imports.
"""
