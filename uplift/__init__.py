"""Companion training package: the Uplift and Upsample model (Einfalt et al., WACV 2023)
trained on mocap-pipeline corpora with the authors' recipe and scored with their protocol.

Modules: ``model`` (the architecture), ``weights`` (the authors' Keras weight files),
``metrics``, ``recipe`` (TrainConfig and the shipped ``configs/*.yaml``), ``data`` (the
batch order), ``train`` (the trainer, checkpoints, resume), ``evaluate`` (the test
protocol, validation, reports), ``predict`` (3D from 2D keypoint files) and ``cli`` (the
``uplift`` command: train, finetune, evaluate, predict).
"""
