"""The Hydra configuration (train.yaml, eval.yaml, predict.yaml and their groups), shipped inside
the package so that the console scripts of an installed wheel find it; the repository's top-level
``conf`` is a link to this folder."""
