"""Rebuild the shipped regressors of the SYNTHETIC body models and ``topologies.yaml``.

    python regressors/build_synthetic.py            # writes into this folder
    python regressors/build_synthetic.py OUT_DIR    # writes elsewhere (tests compare)

The synthetic models (``mocap_pipeline.synthetic``) are not SMPL, so the fitted
Human3.6M regressor cannot apply to them. Instead every target joint gets a point defined
from the model's own rest skeleton (a mix of kinematic joints plus a small offset, e.g.
H36M pelvis = mean of the hips, neck/nose = in front of the face) and about 6 template
vertices whose weighted mean is exactly that point:

1. the 3 vertices nearest the point in each octant around it (24 that surround it;
   vertices moved by the SMPL-X jaw or eyeballs are skipped, so the joints do not depend
   on facial poses) get simplex least-squares weights hitting the point, with a small
   pull towards equal weights so that the weight spreads over the neighbourhood instead
   of two opposite vertices;
2. the 6 largest weights are kept and re-solved (more if 6 cannot hit the point to 0.1 mm).

Everything is computed on the neutral template. The genders are the same mesh scaled
about the pelvis (an affine map, which rows summing to 1 commute with), so the same weights
hit the same targets on every gender.
The output is deterministic; ``tests/test_regressors.py`` checks the shipped files match.
Files: ``<set>_synthetic_smpl.{npz,yaml}`` (the SMPL / SMPL-H synthetic mesh, V = 6890),
``<set>_synthetic_smplx.{npz,yaml}`` (V = 10475) and ``topologies.yaml``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from mocap_pipeline.body import load_body_model
from mocap_pipeline.regressors import load_joint_set, write_matrix_npz
from mocap_pipeline.regressors.fitting import simplex_lstsq
from mocap_pipeline.skeleton import joint_names
from mocap_pipeline.synthetic import write_body_model

PER_OCTANT = 3  # nearest vertices considered per octant around a target point
KEEP = 6  # vertices kept per joint
SPREAD = 1e-6  # m^2: weight of the pull towards equal weights in step 1
HIT_M = 1e-4  # largest allowed distance of the regressed rest joint from its target
NUM_PROBES = 16  # topology fingerprint vertices

# Target points: (kinematic joint mix, offset in metres, model frame y-up, +z front).
_MID_HIPS = {"left_hip": 0.5, "right_hip": 0.5}
_LIMBS = {f"{s}_{j}": ({f"{s}_{j}": 1.0}, (0, 0, 0)) for s in ("left", "right")
          for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")}
_HEAD_CENTRE = ({"head": 1.0}, (0.0, 0.075, 0.0))  # mid-ears height, like the real files
TARGETS = {
    "h36m17": {
        **_LIMBS,
        "pelvis": (_MID_HIPS, (0, 0, 0)),
        "spine": ({"spine2": 1.0}, (0, 0, 0)),
        "thorax": ({"neck": 0.5, "spine3": 0.5}, (0, 0, 0)),
        "neck_nose": ({"head": 1.0}, (0.0, 0.045, 0.09)),  # just inside the face front
        "head": _HEAD_CENTRE,
    },
    "mpi_inf_3dhp17": {
        **_LIMBS,
        "head_top": ({"head": 1.0}, (0.0, 0.16, 0.015)),  # just under the top of the head
        "neck": ({"neck": 1.0}, (0, 0, 0)),
        "pelvis": (_MID_HIPS, (0, 0, 0)),
        "spine": ({"spine1": 0.5, "spine2": 0.5}, (0, 0, 0)),
        "head": _HEAD_CENTRE,
    },
}
TOPOLOGIES = {"synthetic_smpl": "smpl", "synthetic_smplx": "smplx"}
REAL_TOPOLOGIES = {
    "smpl": {"num_vertices": 6890, "description": "the real SMPL / SMPL-H mesh"},
    "smplx": {"num_vertices": 10475, "description": "the real SMPL-X mesh"},
}


def target_points(model, set_name: str) -> np.ndarray:
    """(J, 3) rest-pose target points in metres for the joint set's rows."""
    js = load_joint_set(set_name)
    skeleton = model.rest_joints()
    names = joint_names(model.model_type)
    rows = []
    for name in js.names:
        mix, offset = TARGETS[set_name][name]
        p = sum(w * skeleton[names.index(k)] for k, w in mix.items())
        rows.append(p + np.asarray(offset, dtype=np.float64))
    return np.array(rows)


def eligible_vertices(model) -> np.ndarray:
    """(V,) bool: vertices not skinned to the jaw or the eyeballs."""
    names = joint_names(model.model_type)
    face = [names.index(n) for n in ("jaw", "left_eye", "right_eye") if n in names]
    return ~(model.weights[:, face] > 0).any(axis=1) if face else np.ones(model.num_vertices,
                                                                           bool)


def _spread_weights(points: np.ndarray, target: np.ndarray, spread: float) -> np.ndarray:
    """(m,) simplex weights with sum_i w_i points_i ~= target, pulled towards 1/m each."""
    d = points - target
    m = len(points)
    gram = d @ d.T + spread * np.eye(m)
    return simplex_lstsq(gram, np.full(m, spread / m))


def surrounding_vertices(template: np.ndarray, ok: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Ids of the PER_OCTANT eligible vertices nearest `target` in each of the 8 octants
    around it: the nearest vertices alone often lie on one side of an interior point (a
    hip inside the thigh is nearest the trunk's side), and their hull would miss it."""
    offset = template - target
    dist = np.where(ok, np.linalg.norm(offset, axis=1), np.inf)
    octant = (offset >= 0) @ np.array([1, 2, 4])
    pool = []
    for o in range(8):
        d = np.where(octant == o, dist, np.inf)
        near = np.argsort(d, kind="stable")[:PER_OCTANT]
        pool += [int(i) for i in near if np.isfinite(d[i])]
    return np.array(sorted(pool))


def joint_row(template: np.ndarray, ok: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(V,) weights on ~KEEP template vertices whose weighted mean is `target` (3,)."""
    pool = surrounding_vertices(template, ok, target)
    w = _spread_weights(template[pool], target, SPREAD)
    # rounded, stable order: symmetric neighbourhoods tie, and ties must break alike
    order = np.argsort(-np.round(w, 9), kind="stable")
    for keep in range(KEEP, len(pool) + 1):
        ids = pool[order[:keep]]
        sub = _spread_weights(template[ids], target, 1e-3 * SPREAD)
        if np.linalg.norm(sub @ template[ids] - target) <= HIT_M:
            row = np.zeros(len(template))
            row[ids] = sub
            return row
    raise RuntimeError(f"no vertex set hits the target {target}")


def build_regressor(model, set_name: str) -> np.ndarray:
    """(J, V) weights of one joint set on one synthetic model's template."""
    targets = target_points(model, set_name)
    ok = eligible_vertices(model)
    return np.stack([joint_row(model.v_template, ok, t) for t in targets])


def probes(model) -> dict:
    """Topology fingerprint: vertex ids spread over the mesh and their rest offsets (m)
    from the rest pelvis joint, rounded to 0.1 mm."""
    ids = np.linspace(0, model.num_vertices - 1, NUM_PROBES).round().astype(int)
    offsets = np.round(model.v_template[ids] - model.rest_joints()[0], 4) + 0.0  # no -0.0
    return {"ids": [int(i) for i in ids], "offsets": [[float(x) for x in o] for o in offsets]}


def _sidecar(set_name: str, topology: str, weights: np.ndarray) -> dict:
    return {
        "name": f"{set_name}_{topology}",
        "joint_set": set_name,
        "topology": topology,
        "num_vertices": int(weights.shape[1]),
        "approximate": True,
        "source": "regressors/build_synthetic.py",
        "description": (
            f"{set_name} joints on the project's SYNTHETIC {TOPOLOGIES[topology]} mesh (not "
            "SMPL): each row averages about 6 template vertices around a point defined from "
            "the model's own rest skeleton; for tests and demos only"),
    }


def build(out_dir: Path) -> list[Path]:
    """Write every synthetic regressor and topologies.yaml into `out_dir`; returns paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written, table = [], dict(REAL_TOPOLOGIES)
    with tempfile.TemporaryDirectory() as tmp:
        models = {t: load_body_model(write_body_model(tmp, m, "neutral"))
                  for t, m in TOPOLOGIES.items()}
    for topology, model in models.items():
        table[topology] = {"num_vertices": model.num_vertices,
                           "description": f"the project's synthetic {TOPOLOGIES[topology]} "
                                          "mesh (mocap_pipeline.synthetic)",
                           "tolerance_m": 0.005, "probes": probes(model)}
        for set_name in TARGETS:
            weights = build_regressor(model, set_name)
            stem = out_dir / f"{set_name}_{topology}"
            written.append(write_matrix_npz(stem.with_suffix(".npz"), weights, sparse=True))
            meta = _sidecar(set_name, topology, weights)
            stem.with_suffix(".yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
            written.append(stem.with_suffix(".yaml"))
    path = out_dir / "topologies.yaml"
    path.write_text("# Mesh topologies the shipped regressors are for; written by "
                    "build_synthetic.py.\n" + yaml.safe_dump(table, sort_keys=False,
                                                              default_flow_style=None))
    return written + [path]


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path(__file__).resolve().parent
    for p in build(out):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
