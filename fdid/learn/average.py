"""``fdid average``: one bundle whose classifier is the average of several trained classifiers.

Classifiers trained alike from different initialisations agree on a fault's windows and disagree
on the rare normal windows that look like one, so the average of their probabilities lowers the
normal peaks that set the thresholds more than it lowers a fault's evidence
(docs/learning_experiments.md §12, §21). The members are averaged inside one ONNX graph, so the
bundle format, the daemon and every tool are unchanged: ``classifier.onnx`` still maps a
(B, window, C) normalised window to (B, classes) log-probabilities, now

    log( mean_i exp(log_probabilities_i(x_i)) )      (a log-sum-exp, finite everywhere)

where ``x_i`` is the window normalised as member ``i`` was (an exact affine map from the base
bundle's normalisation; the identity when they are the same). Everything else (detector,
Mahalanobis model, namer, gate) is the base bundle's. The thresholds were placed for the base's
classifier alone, so they must be chosen again (``fdid train --thresholds-only OUT``) and the
gate after them (``fdid gate``); the command says so.

The first member alone is written beside it (``classifier-first.onnx``): where it is sure
enough of "no fault" that the average could not reach a trigger threshold, the daemon runs it
alone (:meth:`fdid.bundle.Bundle.decision_log_probabilities`), so an average of K costs about
one network on most windows. On the others the rest of the average runs
(``classifier-rest.onnx``: the averaged graph cut below the first member, fed its output), so
a window that could trigger costs the K networks, not K + 1, and its result is the whole
graph's, node for node.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from fdid.bundle import FIRST_MEMBER, MANIFEST, REST_MEMBERS, load_bundle, sha256_file
from fdid.errors import BundleError

INPUT_KEYS = ("channels", "rate_hz", "window", "stride")


def _affine(base: dict[str, list[float]], member: dict[str, list[float]]) -> tuple | None:
    """(scale, shift) with member-normalised x = base-normalised x · scale + shift; None when the
    normalisations are the same."""
    mb, sb = np.asarray(base["mean"]), np.asarray(base["std"])
    mm, sm = np.asarray(member["mean"]), np.asarray(member["std"])
    if np.array_equal(mb, mm) and np.array_equal(sb, sm):
        return None
    return (sb / sm).astype(np.float32), ((mb - mm) / sm).astype(np.float32)


def average_graph(models: list[Any], affines: list[tuple | None]) -> Any:
    """ONNX classifiers (input ``x``, one output of log-probabilities) → one model whose output,
    named as the first member's, is the log of their mean probability."""
    import onnx
    from onnx import compose, helper, numpy_helper

    first = models[0]
    out_name = first.graph.output[0].name
    nodes, inits, outs = [], [], []
    for i, (m, aff) in enumerate(zip(models, affines, strict=True)):
        if len(m.graph.input) != 1 or len(m.graph.output) != 1:
            raise BundleError("a classifier to average has one input and one output")
        p = compose.add_prefix(m, prefix=f"m{i}_")
        g = p.graph
        x_in = g.input[0].name
        if aff is None:
            nodes.append(helper.make_node("Identity", ["x"], [x_in]))
        else:
            inits += [numpy_helper.from_array(aff[0], f"m{i}_scale"),
                      numpy_helper.from_array(aff[1], f"m{i}_shift")]  # fmt: skip
            nodes.append(helper.make_node("Mul", ["x", f"m{i}_scale"], [f"m{i}_scaled"]))
            nodes.append(helper.make_node("Add", [f"m{i}_scaled", f"m{i}_shift"], [x_in]))
        nodes.extend(g.node)
        inits.extend(g.initializer)
        outs.append(g.output[0].name)
    n = len(outs)
    # log mean exp, stably: top + log(Σ exp(l_i - top)) - log n
    nodes.append(helper.make_node("Max", outs, ["avg_top"]))
    for i, o in enumerate(outs):
        nodes.append(helper.make_node("Sub", [o, "avg_top"], [f"avg_d{i}"]))
        nodes.append(helper.make_node("Exp", [f"avg_d{i}"], [f"avg_e{i}"]))
    nodes.append(helper.make_node("Sum", [f"avg_e{i}" for i in range(n)], ["avg_sum"]))
    nodes.append(helper.make_node("Log", ["avg_sum"], ["avg_log"]))
    nodes.append(helper.make_node("Add", ["avg_top", "avg_log"], ["avg_lse"]))
    inits.append(numpy_helper.from_array(np.array(np.log(n), np.float32), "avg_log_n"))
    nodes.append(helper.make_node("Sub", ["avg_lse", "avg_log_n"], [out_name]))
    graph = helper.make_graph(
        nodes, "averaged_classifier", [first.graph.input[0]], [first.graph.output[0]], inits
    )
    model = helper.make_model(graph, opset_imports=list(first.opset_import))
    model.ir_version = first.ir_version
    onnx.checker.check_model(model)
    return model


def rest_graph(model: Any) -> tuple[Any, str]:
    """An averaged classifier (:func:`average_graph`, two members or more) → (the same graph
    without its first member's nodes, the name of the tensor it takes in their place: the first
    member's log-probabilities, beside ``x``). The nodes after that tensor are the average's
    own, so fed the first member's output it gives the average's, bit for bit."""
    from onnx import shape_inference, utils

    top = [n for n in model.graph.node if n.op_type == "Max" and list(n.output) == ["avg_top"]]
    if len(top) != 1 or len(top[0].input) < 2:
        raise BundleError("not an averaged classifier of two or more members (fdid average)")
    first_out = top[0].input[0]
    typed = shape_inference.infer_shapes(model)  # the cut tensor's type, for the new input
    rest = utils.Extractor(typed).extract_model(["x", first_out], [model.graph.output[0].name])
    return rest, first_out


def write_average(
    base: Path, members: list[Path], out: Path, command: str, include_base: bool = True
) -> dict[str, Any]:
    """Write ``out``: ``base`` with its classifier averaged with the ``members``' (bundles of the
    same inputs and classes), or replaced by the members' average when not ``include_base``;
    returns the new manifest. A BundleError saying what differs."""
    import onnx

    base, out = Path(base), Path(out)
    if out.resolve() in {Path(p).resolve() for p in [base, *members]}:
        raise BundleError(f"{out}: write the averaged bundle to a folder of its own")
    b = load_bundle(base)
    others = [load_bundle(p) for p in members]
    bm = b.manifest
    for o in others:
        differ = [k for k in INPUT_KEYS if o.manifest["input"].get(k) != bm["input"].get(k)]
        if o.classes != b.classes:
            differ.append("classes")
        if o.normaliser.relative != b.normaliser.relative:
            differ.append("normalisation.relative_channels")
        if differ:
            raise BundleError(f"{o.path}: other {', '.join(differ)} than {base}: not averaged")
    if not include_base and not others:
        raise BundleError("an average without the base's classifier needs a member")
    sources = ([base] if include_base else []) + list(members)
    loaded = ([b] if include_base else []) + others
    files = [x.path / x.manifest["classifier"]["file"] for x in loaded]
    affines = [_affine(bm["normalisation"], x.manifest["normalisation"]) for x in loaded]
    graphs = [onnx.load(str(f)) for f in files]
    model = average_graph(graphs, affines)
    m = json.loads(json.dumps(bm))
    shutil.copytree(b.path, out, dirs_exist_ok=True)
    cfile = out / m["classifier"]["file"]
    onnx.save(model, str(cfile))
    m["files"][m["classifier"]["file"]] = sha256_file(cfile)
    for name in (FIRST_MEMBER, REST_MEMBERS):  # the base's own, were it an average
        m["files"].pop(name, None)
        (out / name).unlink(missing_ok=True)
    m["classifier"].pop("first_member", None)
    if len(graphs) > 1:  # the first member alone: the daemon runs the rest only where it must
        onnx.save(average_graph(graphs[:1], affines[:1]), str(out / FIRST_MEMBER))
        m["files"][FIRST_MEMBER] = sha256_file(out / FIRST_MEMBER)
        rest, first_input = rest_graph(model)
        onnx.save(rest, str(out / REST_MEMBERS))
        m["files"][REST_MEMBERS] = sha256_file(out / REST_MEMBERS)
        m["classifier"]["first_member"] = {
            "file": FIRST_MEMBER,
            "members": len(graphs),
            "rest": {"file": REST_MEMBERS, "first_input": first_input},
        }
    m["classifier"]["members"] = [
        {"bundle": str(p), "sha256": sha256_file(f),
         "training": x.manifest.get("training", {}).get("command")}
        for p, f, x in zip(sources, files, loaded, strict=True)
    ]  # fmt: skip
    m["training"]["averaged"] = {"command": command, "thresholds": "the base's: choose again"}
    # every campaign the bundle learnt from: the base's (its detector, normalisation, namer) and
    # each member's (a member may have seen campaigns the base did not, e.g. its negatives)
    learnt = set(m["training"].get("data", []))
    for x in others:
        learnt |= set(x.manifest.get("training", {}).get("data", []))
    m["training"]["data"] = sorted(learnt)
    (out / MANIFEST).write_text(json.dumps(m, indent=1) + "\n")
    load_bundle(out)  # as the daemon will load it
    return m
