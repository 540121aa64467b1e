"""Training's own scoring (the Mahalanobis fit, hard negatives, thresholds) with ONNX Runtime:
the network exported to ONNX in memory and run as the daemon runs it. On this machine's CPU that
is about five times faster than torch's LSTMs, and the scores that place the thresholds are the
daemon's own (torch and ONNX Runtime differ by ~1e-5)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from fdid.bundle import session_options
from fdid.learn.export import to_onnx
from fdid.learn.models import AutoEnc, Dclnn, ErrorHead, ProbHead


class OrtScorer:
    """A fixed network as a function of (N, window, C) normalised windows → (N, K) outputs:
    an autoencoder gives its error vectors, a DCLNN its class log-probabilities."""

    def __init__(self, net: AutoEnc | Dclnn, threads: int, batch: int = 4096) -> None:
        import onnxruntime as ort

        cfg = net.cfg
        head = ErrorHead(net) if isinstance(net, AutoEnc) else ProbHead(net)
        self.outputs = 2 * cfg.channels if isinstance(net, AutoEnc) else cfg.n_classes
        was_training = net.training
        net.eval()
        with tempfile.TemporaryDirectory(prefix="fdid-score-") as d:  # the exporter wants a path
            path = Path(d) / "net.onnx"
            to_onnx(head.eval(), cfg.window, cfg.channels, path, "y")
            model = path.read_bytes()
        net.train(was_training)
        self._session = ort.InferenceSession(
            model, session_options(threads), providers=["CPUExecutionProvider"]
        )
        self._batch = batch

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32)
        out = [
            self._session.run(None, {"x": x[i : i + self._batch]})[0]
            for i in range(0, len(x), self._batch)
        ]
        return np.concatenate(out) if out else np.zeros((0, self.outputs), np.float32)
