"""The paper's Tables 2 and 3 (mu, sigma over its 10 scenarios), as printed in the seed paper.

Table 2: position error at the end of the run [km]; Table 3: total input (the paper's index,
reported without a unit). Keys: (table, p, controller).
"""

from __future__ import annotations

from ringmpc.agents.kinds import PAPER_CONTROLLERS

_CONTROLLERS = PAPER_CONTROLLERS
_TABLE2 = {  # p: CentMPC, FD-MPC, DMPC-IS as (mu, sigma)
    2: ((1.466, 0.942), (91.878, 32.648), (2.582, 2.128)),
    4: ((0.684, 0.028), (67.957, 29.708), (0.584, 0.046)),
    6: ((0.675, 0.029), (52.476, 24.136), (0.574, 0.031)),
    8: ((0.674, 0.033), (39.680, 18.735), (0.575, 0.029)),
    10: ((0.673, 0.034), (29.082, 13.812), (0.577, 0.028)),
}
_TABLE3 = {
    2: ((2.526, 0.258), (1.608, 0.318), (3.625, 0.836)),
    4: ((2.086, 0.236), (2.076, 0.300), (2.206, 0.191)),
    6: ((1.991, 0.207), (2.337, 0.222), (2.133, 0.188)),
    8: ((1.965, 0.196), (2.498, 0.139), (2.108, 0.187)),
    10: ((1.953, 0.203), (2.623, 0.113), (2.098, 0.187)),
}
TABLE_METRICS = {2: "position_error_mean_km", 3: "total_input"}  # the runs.csv column

PAPER: dict[tuple[int, int, str], tuple[float, float]] = {
    (table, p, c): cell
    for table, values in ((2, _TABLE2), (3, _TABLE3))
    for p, cells in values.items()
    for c, cell in zip(_CONTROLLERS, cells, strict=True)
}
