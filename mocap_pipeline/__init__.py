"""mocap-pipeline: AMASS SMPL-family motion capture to sharded 2D-3D pose corpora.

Data flow (see README "Architecture"): sources -> resample -> body + regressors ->
cameras + placement -> shards -> loader.
"""

__version__ = "0.1.0"
