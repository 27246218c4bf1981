"""Training slip models: frames to feature rows, forests and spectral detectors, ONNX export."""
