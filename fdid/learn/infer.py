"""Training's own scoring (the Mahalanobis fit, hard negatives, thresholds) with ONNX Runtime:
the network exported to ONNX and run as the daemon runs it, on as many batches at once as training
has threads. On the 2-core development machine that scores a window in ~95 µs against torch's
~195 µs, and the scores that place the thresholds are the daemon's own (its session options;
the classifier's bit for bit, the detector's batched to ~1e-6; torch differs by ~1e-5)."""

from __future__ import annotations

import math
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from fdid.bundle import session_options
from fdid.learn.export import to_onnx
from fdid.learn.models import AutoEnc, Dclnn, ErrorHead, ProbHead


class OrtScorer:
    """A fixed network as a function of (N, window, C) normalised windows → (N, K) outputs:
    an autoencoder gives its error vectors, a DCLNN its class log-probabilities."""

    def __init__(self, net: AutoEnc | Dclnn, threads: int, batch: int = 1024) -> None:
        cfg = net.cfg
        if isinstance(net, AutoEnc):
            head, self.outputs = ErrorHead(net), 2 * cfg.channels
        else:
            head, self.outputs = ProbHead(net), cfg.n_classes
        was_training = net.training
        with tempfile.TemporaryDirectory(prefix="fdid-score-") as d:  # the exporter wants a path
            path = Path(d) / "net.onnx"
            to_onnx(head.eval(), cfg.window, cfg.channels, path, "y")  # eval() reaches the net
            model = path.read_bytes()
        net.train(was_training)
        self._open(model, threads, batch)

    @classmethod
    def from_file(cls, path: Path, outputs: int, threads: int, batch: int = 1024) -> OrtScorer:
        """A bundle's exported network (its detector or classifier file) run the same way."""
        self = cls.__new__(cls)
        self.outputs = outputs
        self._open(Path(path).read_bytes(), threads, batch)
        return self

    def _open(self, model: bytes, threads: int, batch: int) -> None:
        import onnxruntime as ort

        # one single-threaded session run on ``threads`` batches at once: a third faster here
        # than one session with that many threads, and the same numbers as the daemon's session
        self._session = ort.InferenceSession(
            model, session_options(1), providers=["CPUExecutionProvider"]
        )
        self._workers = max(1, threads)
        self._batch = batch

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32)
        if not len(x):
            return np.zeros((0, self.outputs), np.float32)
        # equal batches of at most ``batch``, as many as a multiple of the workers when there are
        # enough windows: 1400 windows on 2 workers are 2 batches of 700, not 1024 and 376
        k = self._workers
        n = min(len(x), k * math.ceil(len(x) / (k * self._batch)))
        size = math.ceil(len(x) / n)
        chunks = [x[i : i + size] for i in range(0, len(x), size)]
        if len(chunks) == 1 or k == 1:
            return np.concatenate([self._run(c) for c in chunks])
        with ThreadPoolExecutor(min(self._workers, len(chunks))) as pool:  # ORT frees the GIL
            return np.concatenate(list(pool.map(self._run, chunks)))

    def _run(self, x: np.ndarray) -> np.ndarray:
        return self._session.run(None, {"x": x})[0]


class BoundedEvidence:
    """An averaged classifier's fault evidence (K members) for choosing thresholds above
    ``floor``, at about one member's cost: (N, window, C) normalised windows → (N,) evidence,
    exact wherever it could be above ``floor``; elsewhere an upper bound below ``floor``, from
    the first member alone (the average's P(no fault) is at least its P / K, so the evidence is
    at most log(K / P - 1)). The highest evidence of a set of windows, and so an empirical
    threshold with no alarm allowed, is then exact when it is above ``floor``."""

    def __init__(
        self, first: OrtScorer, average: OrtScorer, members: int, floor: float, none: int
    ) -> None:
        from fdid.bundle import first_alone_log_none

        bound = first_alone_log_none(members, floor)
        if bound is None:
            raise ValueError(f"no bound below {floor} for an average of {members}")
        self.floor, self._bound, self._k, self._none = floor, bound, members, none
        self._first, self._average = first, average
        self.exact = 0  # windows the average ran on

    def __call__(self, x: np.ndarray) -> np.ndarray:
        from fdid.decision import fault_evidence_batch

        lp0 = np.asarray(self._first(x), np.float64)
        sure = lp0[:, self._none] > self._bound
        ev = np.empty(len(x))
        ev[sure] = np.log(self._k * np.exp(-lp0[sure, self._none]) - 1.0)
        if not sure.all():
            ev[~sure] = fault_evidence_batch(self._average(x[~sure]), self._none)
        self.exact += int((~sure).sum())
        return ev
