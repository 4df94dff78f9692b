"""The paper's own Table 1 (RMSE of x_e [m], y_e [m], phi_e [rad]; its rank per error),
transcribed as printed, to be shown beside this project's figures. Never used to tune."""

from __future__ import annotations

#: Table 1's five columns, in its order, as this project's built-in scenario names.
SCENARIOS = ("fault-free", "bump-left", "bump-right", "flat-left", "flat-right")

#: TABLE1[error][controller] = (five RMSEs in SCENARIOS order, the paper's rank).
TABLE1: dict[str, dict[str, tuple[tuple[float, ...], int]]] = {
    "x_e": {
        "robust": ((0.0156, 1.3897, 1.7950, 0.1430, 0.1434), 3),
        "adaptive": ((0.0036, 1.3777, 1.7830, 0.1310, 0.1314), 2),
        "resilient": ((0.6948, 5.5747, 5.1694, 6.8214, 6.8219), 4),
        "antifragile": ((0.0025, 1.3766, 1.7819, 0.1299, 0.1300), 1),
    },
    "y_e": {
        "robust": ((0.0005, 0.3538, 1.2162, 0.1689, 0.6052), 2),
        "adaptive": ((0.0007, 0.3540, 1.2159, 0.1691, 0.6053), 3),
        "resilient": ((0.0316, 0.3848, 1.2851, 0.1999, 0.6362), 4),
        "antifragile": ((0.0002, 0.3529, 1.2170, 0.1681, 0.6043), 1),
    },
    "phi_e": {
        "robust": ((0.05521, 0.2573, 0.3441, 0.2332, 0.8642), 1),
        "adaptive": ((0.0917, 0.7628, 0.0807, 0.6785, 1.3898), 4),
        "resilient": ((0.5569, 0.2976, 0.3844, 0.2133, 0.8945), 2),
        "antifragile": ((0.0707, 0.1838, 0.1016, 0.6195, 1.3807), 3),
    },
}


def paper_rmse(error: str, controller: str, scenario: str) -> float | None:
    row = TABLE1.get(error, {}).get(controller)
    if row is None or scenario not in SCENARIOS:
        return None
    return row[0][SCENARIOS.index(scenario)]


def paper_rank(error: str, controller: str) -> int | None:
    row = TABLE1.get(error, {}).get(controller)
    return None if row is None else row[1]
