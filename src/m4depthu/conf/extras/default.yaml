# Utilities of the train entry point (lightning-hydra-template's extras); all off by default.
# print the composed configuration as a tree (rich) before training: extras.print_config=true
print_config: false
# silence every Python warning (also in subprocesses, via PYTHONWARNINGS): extras.ignore_warnings=true
ignore_warnings: false
# refuse to start a run without tags (train.py: error: ..., exit status 2): extras.enforce_tags=true tags=[beta_sweep]
enforce_tags: false
