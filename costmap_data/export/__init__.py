"""Export a trained run's network for use outside Python (ONNX, TorchScript).

The exported graph is self-contained: input ``image``, uint8 ``(N, H, W, 3)`` BGR at the network's input size
(``Predictor.input_size``, e.g. 640x512: H = 512, W = 640); output ``cost``, float32 ``(N, out_h, out_w)``
(128 x 160 for every preset) in [0, 1] (1 = no track). The run's normalisation ((pixel - mean) / std per BGR channel,
recorded in the checkpoint) and the clipping to [0, 1] are inside the graph, so a C++ or ROS node only hands over the
camera image resized to the input size. The batch size N is dynamic.
"""

from costmap_data.export.export import FORMATS, ExportResult, export_run

__all__ = ["FORMATS", "ExportResult", "export_run"]
