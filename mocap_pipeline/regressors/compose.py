"""A regressor for another mesh topology: the fitted matrix times a deformation transfer.

If target-mesh vertices are ``v_t = M v_s`` (M: (V_t, V_s), e.g. SMPL vertices from SMPL-X
ones) and joints are ``j = R v_t`` (R: (J, V_t), e.g. the fitted Human3.6M matrix), then
``j = (R M) v_s``: the (J, V_s) product is a regressor on the source mesh that gives
exactly the joints of applying the two matrices in turn.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError


def compose(vertex_weights: np.ndarray, rows: np.ndarray, cols: np.ndarray,
            weights: np.ndarray, num_source: int) -> np.ndarray:
    """(J, V_t) regressor times the sparse (V_t, V_s) transfer given as COO triplets
    (rows: target vertex, cols: source vertex, weights) -> (J, V_s) float64."""
    num_target = vertex_weights.shape[1]
    if len(rows) and (rows.max() >= num_target or cols.max() >= num_source):
        raise ConfigError(f"the transfer maps onto {rows.max() + 1}+ target vertices but the "
                          f"regressor has {num_target} columns: wrong transfer file or "
                          "direction")
    out = np.zeros((vertex_weights.shape[0], num_source))
    # column c of the product: sum over the transfer entries (r, c, w) of w * R[:, r]
    np.add.at(out.T, cols, (vertex_weights[:, rows] * weights).T)
    return out
