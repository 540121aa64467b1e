"""``fdid eval``: the shipped ONNX bundle (what users run) against test campaigns and baselines."""
