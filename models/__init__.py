"""navcam's models: trained ONNX files, their model cards (README.md) and the training code (train/)."""
