"""MMIPN: the multimodal grasp-intention network, its dataset, training and ablation.

Modules: ``dataset`` (on-disk format, reader, writer, synthetic maker), ``model`` (MMIPN and
MMIPNSelect), ``train`` (training, checkpoints, ``mirage train``), ``evaluate`` (metrics,
baselines, ablation, ``mirage evaluate`` / ``mirage ablation``), ``estimator`` (inference).
Import the submodules directly; this package imports nothing, so importing it is cheap.
"""
