"""Reference outputs of the TensorFlow original (``golden/*.npz``, from ../shared/spec/golden) and
the deterministic weights and inputs they were computed from. Used by the tests and by
bench/fidelity_vs_reference.py; not part of the installed package."""
