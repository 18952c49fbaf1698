"""Companion training package: the Uplift and Upsample model pre-trained on
mocap-pipeline corpora (model.py, metrics.py, train.py)."""
