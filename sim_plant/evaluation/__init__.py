"""``afc-eval``: the paper's Table 1 and Fig. 10 regenerated through the whole node code in
lock-step, and what goes past the paper (seeds and intervals, recorded runs re-plotted from
the bus log, ablations, the curvature probe of antifragility, sweeps on a pool or on Dask).

It drives the simulator, so it lives on the simulator's side; ``afc_embedded`` (what runs on
the chair) imports nothing from here.
"""
