"""Imitation training: datasets from expert labels, the training loop, checkpoints, MLflow."""
