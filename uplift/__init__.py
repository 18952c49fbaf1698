"""Companion training package: the Uplift and Upsample model (Einfalt et al., WACV 2023)
trained on mocap-pipeline corpora with the authors' recipe and scored with their protocol.

Modules: ``model`` (the architecture), ``weights`` (the authors' Keras weight files),
``metrics``, ``recipe`` (TrainConfig and the shipped ``configs/*.yaml``), ``data`` (the
batch order), ``training`` (a run's state and its setup), ``train`` (the training step,
loop and epoch end), ``checkpoint`` (save, resume), ``evaluate`` (the test protocol,
validation, quick scores), ``scores`` (errors, means, PCK / AUC), ``report``, ``predict``
(3D from 2D keypoint files) and ``cli`` (the ``uplift`` command, also ``python -m
uplift``: train, finetune, evaluate, predict).
"""
