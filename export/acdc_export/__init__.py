"""acdc-export: the torch side of acdc-edge (ACDC-Net, losses, training, ONNX export)."""

__version__ = "0.1.0"
