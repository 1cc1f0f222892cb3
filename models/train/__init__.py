"""Training, export and int8 quantisation of navcam's models (PyTorch on the CPU; never run in CI).

One command per model, run from the repository root with the venv's Python:

    python -m models.train.classifier --data DIR --out models/classifier_int8.onnx

See models/README.md for the model cards and how each committed model was made.
"""
