"""Training a gap-filling LSTM on complete (or nearly complete) captures.

Each step draws chunks of hips-centred poses at the model's frame rate, turns them about the
vertical by a random angle (the captures face every way), hides markers the way real
occlusions do (distal markers more often, gaps from 0.1 s to a few seconds, sometimes two
neighbours at once; optionally 3-30 markers together), adds Gaussian noise of ``alpha``
standard deviations to what stays visible (Eq. 7) and asks the network for the clean
features.  Training stops early when the loss on the held-out validation part stops
improving, or at the step or time limit.
"""

from __future__ import annotations

import copy
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.fill.lstm._bundle import (
    DECODE,
    FORMAT,
    MODELS,
    LstmModel,
    _torch,
    make_model,
    save_model,
)
from mocapkit.fill.lstm._features import INPUTS, Featurizer, fill_unknown
from mocapkit.fill.lstm._infer import fill_positions, subject_columns, unit_scale
from mocapkit.fill.lstm._objective import Objective
from mocapkit.fill.lstm._skeleton import bone_tree, occlusion_weights
from mocapkit.trial import Trial


@dataclass
class TrainOptions:
    """Everything that shapes a training run (saved in the model's config)."""

    model: str = "bilstm"
    width: int = 128
    depth: int = 2
    rate: float = 60.0  # model frame rate: 120 Hz captures run as two 60 Hz phases
    chunk: int = 192  # frames per training sequence (model rate)
    window: int = 384  # frames per inference window (model rate)
    batch: int = 32
    lr: float = 1e-3
    noise: float = 0.3  # alpha of Eq. 7
    bone_loss: float | None = None  # weight of the bone-length term (None: the model's default)
    inputs: str | None = None  # "zero" or "interp" for unknown rows (None: model default)
    max_steps: int = 3000
    max_minutes: float = 25.0
    eval_every: int = 100
    patience: int = 6  # evaluations without improvement before stopping
    val_fraction: float = 0.1
    test_fraction: float = 0.2
    min_gap_s: float = 0.1
    max_gap_s: float = 3.0
    group: float = 0.0  # share of chunks that also lose 3-30 markers at once
    seed: int = 0
    device: str = "auto"
    threads: int | None = None


@dataclass
class _Sequence:
    Y: np.ndarray  # (n, M, 3) mm, hips-centred
    origin: str  # file and frames, for the record


def split_ranges(n: int, val: float, test: float) -> dict[str, tuple[int, int]]:
    """Frame ranges of the train / validation / test parts of an ``n``-frame trial (in
    time order, so that no window straddles two parts)."""
    a = int(round(n * (1 - val - test)))
    b = int(round(n * (1 - test)))
    return {"train": (0, a), "val": (a, b), "test": (b, n)}


def _load(sources: Sequence, markers: list[str]) -> list[tuple[str, np.ndarray, float]]:
    from mocapkit.io import read

    out = []
    for src in sources:
        trial = src if isinstance(src, Trial) else read(src)
        name = str(trial.source.get("path", src if not isinstance(src, Trial) else "trial"))
        subjects, lacking = subject_columns(trial, markers)
        if not subjects:
            raise MocapkitError(f"training data lacks markers {lacking[:8]}", path=name)
        for cols in subjects:
            out.append((name, trial.positions[:, cols] * unit_scale(trial.units), trial.rate))
    return out


def _up_axis(Y: np.ndarray) -> int:
    """The vertical axis: the one along which the markers spread most within a frame
    (bodies are taller than wide), measured over the whole capture."""
    spread = np.nanmedian(np.nanmax(Y, axis=1) - np.nanmin(Y, axis=1), axis=0)
    return int(np.argmax(spread))


def _yaw(angle: np.ndarray, up: int) -> np.ndarray:
    """(B, 3, 3) rotations by ``angle`` about axis ``up``."""
    a, b = [i for i in range(3) if i != up]
    R = np.zeros((len(angle), 3, 3))
    R[:, up, up] = 1.0
    R[:, a, a] = R[:, b, b] = np.cos(angle)
    R[:, a, b], R[:, b, a] = -np.sin(angle), np.sin(angle)
    return R


class _Sampler:
    """Draws training or validation batches: clean targets and corrupted inputs."""

    def __init__(
        self,
        seqs: list[_Sequence],
        feat: Featurizer,
        opts: TrainOptions,
        up: int,
        weights: np.ndarray,
        inputs: str = "zero",
    ):
        self.seqs = [s for s in seqs if len(s.Y) >= 8]
        if not self.seqs:
            raise MocapkitError("not enough frames to train on")
        self.feat, self.opts, self.up, self.weights = feat, opts, up, weights
        self.inputs = inputs
        lens = np.array([len(s.Y) for s in self.seqs], dtype=float)
        self.p = lens / lens.sum()

    def chunks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        T = self.opts.chunk
        out = np.empty((n, T, self.feat.tree.n_markers, 3))
        for i in range(n):
            Y = self.seqs[rng.choice(len(self.seqs), p=self.p)].Y
            if len(Y) <= T:  # short sequence: repeat its last frame
                Y = np.concatenate([Y, np.repeat(Y[-1:], T - len(Y), axis=0)])
            s = rng.integers(0, len(Y) - T + 1)
            out[i] = Y[s : s + T]
        R = _yaw(rng.uniform(0, 2 * np.pi, n), self.up)
        return np.einsum("bij,btmj->btmi", R, out)

    def masks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        o, T, tree = self.opts, self.opts.chunk, self.feat.tree
        M = tree.n_markers
        lo = max(1.0, o.min_gap_s * o.rate)
        hi = max(lo + 1, min(o.max_gap_s * o.rate, 0.9 * T))
        mask = np.zeros((n, T, M), dtype=bool)
        for b in range(n):
            for _ in range(rng.integers(1, 5)):
                k = rng.choice(M, p=self.weights)
                ks = [k]
                if rng.random() < 0.3:  # a neighbour hidden with it (a wrist bar, a foot)
                    near = list(tree.children(k)) + (
                        [tree.parent[k]] if tree.parent[k] >= 0 else []
                    )
                    if near:
                        ks.append(rng.choice(near))
                length = int(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                s = rng.integers(0, T - length + 1)
                mask[b, s : s + length, ks] = True
            if o.group > 0 and rng.random() < o.group:  # a limb or more behind something
                k = int(np.exp(rng.uniform(np.log(3), np.log(min(30, M - 1)))))
                length = int(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                s = rng.integers(0, T - length + 1)
                mask[b, s : s + length, rng.choice(M, size=k, replace=False)] = True
        return mask

    def batch(self, rng: np.random.Generator, n: int):
        """Corrupted input (NaN where it has no value), its known flags, the clean target
        and its known flags."""
        Y = self.chunks(rng, n)
        mask = self.masks(rng, n)
        B, T, M, _ = Y.shape
        # the features are per frame (the origin is already removed), so a whole batch
        # goes through as one long sequence
        flat = Y.reshape(B * T, M, 3)
        zero = np.zeros((B * T, 3))
        X, known_t = self.feat.features(flat, zero)
        Xc, known_in = self.feat.features(np.where(mask.reshape(B * T, M, 1), np.nan, flat), zero)
        known_in &= known_t
        if self.inputs == "interp":
            Xc = fill_unknown(Xc, known_in, period=T)
        shape = (B, T, M)
        return (
            Xc.reshape(*shape, 3),
            known_in.reshape(shape),
            np.nan_to_num(X).reshape(*shape, 3),
            known_t.reshape(shape),
        )


def train(
    sources: Sequence,
    out_dir: str | Path,
    chains: Sequence[Sequence[str]],
    markers: Sequence[str] | None = None,
    centre_markers: Sequence[str] = (),
    options: TrainOptions | None = None,
    resume: bool = False,
    progress: bool = True,
    log=None,
) -> LstmModel:
    """Train a model and save it (best validation state) into ``out_dir``.

    Parameters
    ----------
    sources : sequence of path or Trial
        Training captures; each subject carrying ``markers`` is used.
    out_dir : path
        Receives ``config.json``, ``model.pt`` and ``checkpoint.pt``.
    chains : list of list of str
        Bone chains; with ``markers=None`` their markers are the marker set.
    markers : list of str, optional
    centre_markers : list of str
        Markers whose mean is the origin (the hips); all markers when empty.
    options : TrainOptions
    resume : bool
        Continue from ``out_dir/checkpoint.pt``.
    progress : bool
        Show a progress bar on stderr.
    log : callable, optional
        Called with one line of text per evaluation.

    Returns
    -------
    LstmModel
    """
    torch = _torch()
    from tqdm import tqdm

    o = options or TrainOptions()
    if o.model not in MODELS:
        raise MocapkitError(f"unknown model {o.model!r}; use one of {sorted(MODELS)}")
    for name in ("width", "depth", "chunk", "window", "batch", "max_steps", "eval_every"):
        if int(getattr(o, name)) < 1:
            raise MocapkitError(f"training option {name} must be at least 1")
    if not (o.rate > 0 and o.noise >= 0 and 0 <= o.val_fraction + o.test_fraction < 0.9):
        raise MocapkitError(
            "training options: rate > 0, noise >= 0 and val + test "
            "fractions below 0.9 are required"
        )
    if not 0 <= o.group <= 1:
        raise MocapkitError("training option group is a share of chunks, from 0 to 1")
    if o.chunk < 8:
        raise MocapkitError("training chunks need at least 8 frames")
    rep, bidir, default_bone, default_inputs = MODELS[o.model]
    bone_w = default_bone if o.bone_loss is None else float(o.bone_loss)
    inputs = default_inputs if o.inputs is None else o.inputs
    if inputs not in INPUTS:
        raise MocapkitError(f"unknown inputs {inputs!r}; use one of {INPUTS}")
    if o.threads:
        torch.set_num_threads(int(o.threads))
    device = ("cuda" if torch.cuda.is_available() else "cpu") if o.device == "auto" else o.device
    torch.manual_seed(o.seed)
    rng = np.random.default_rng(o.seed)
    markers = list(markers or dict.fromkeys(m for c in chains for m in c))
    tree = bone_tree(markers, chains)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    # -- data: split each capture in time, decimate to the model rate (one sequence/phase)
    data = _load(sources, markers)
    parts: dict[str, list[_Sequence]] = {"train": [], "val": [], "test": []}
    split_record = []
    provisional = Featurizer(
        rep,
        tree,
        np.ones(len(markers)),
        [markers.index(m) for m in centre_markers] or list(range(len(markers))),
    )
    for name, Y, rate in data:
        step = max(1, int(round(rate / o.rate)))
        ranges = split_ranges(len(Y), o.val_fraction, o.test_fraction)
        split_record.append(
            {
                "file": name,
                "rate": rate,
                "frames": len(Y),
                **{k: list(v) for k, v in ranges.items()},
            }
        )
        for part, (a, b) in ranges.items():
            for ph in range(step):
                Yp = Y[a:b][ph::step]
                if len(Yp):
                    c = provisional.centre(Yp)
                    parts[part].append(_Sequence(Yp - c[:, None], f"{name}[{a}:{b}]"))
    if not parts["train"]:
        raise MocapkitError("no training frames (check the split fractions)")
    train_Y = np.concatenate([s.Y for s in parts["train"]])
    reference = provisional.subject_lengths(train_Y)
    reference[~tree.bones] = 0.0
    feat = Featurizer(rep, tree, reference, provisional.centre_rows)
    up = _up_axis(train_Y)
    weights = occlusion_weights(markers)
    sampler = _Sampler(parts["train"], feat, o, up, weights, inputs)
    val_sampler = _Sampler(parts["val"] or parts["train"], feat, o, up, weights, inputs)

    config = _model_config(
        o, rep, markers, chains, centre_markers, reference, up, inputs, bidir, bone_w
    )
    config["training"]["split"] = split_record
    model = make_model(config)
    net = model.net.to(device)

    _normalise(net, sampler, len(markers), o.seed)  # sigma(X)

    obj = Objective(net, tree, reference, rep, bone_w, o.noise, device)

    val_rng = np.random.default_rng(o.seed + 1)
    val_batches = [obj.tensors(val_sampler.batch(val_rng, o.batch)) for _ in range(4)]

    def validate() -> float:
        net.eval()
        with torch.no_grad():
            tot = []
            for zin, kin, zt, kt in val_batches:
                err = ((net(zin, (~kin).float()) - zt) ** 2).reshape(*zt.shape[:2], -1, 3)
                tot.append(err.sum(3)[kt & ~kin].mean().item())
        net.train()
        return float(np.mean(tot))

    opt = torch.optim.Adam(net.parameters(), lr=o.lr)
    step, best, best_state, stale, history, elapsed0 = 0, np.inf, None, 0, [], 0.0
    cpu0 = 0.0  # CPU seconds of all threads (process time), counted across a resume
    ckpt = out_dir / "checkpoint.pt"
    if resume and ckpt.is_file():
        state = torch.load(ckpt, map_location=device, weights_only=True)
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        step, best, stale = int(state["step"]), float(state["best"]), int(state["stale"])
        best_state = state["best_net"]
        history = json.loads(state["history"])
        elapsed0 = float(state["elapsed"])
        cpu0 = float(state.get("cpu", 0.0))
        rng.bit_generator.state = json.loads(state["rng"])

    t0, c0 = time.monotonic() - elapsed0, time.process_time() - cpu0
    bar = tqdm(
        total=o.max_steps,
        initial=step,
        disable=None if progress else True,
        file=sys.stderr,
        desc=f"train {o.model}",
        unit="step",
    )
    net.train()
    stop = "max_steps"
    while step < o.max_steps:
        loss, fit, bone = obj.step(opt, sampler.batch(rng, o.batch))
        step += 1
        bar.update(1)
        if step % o.eval_every == 0 or step == o.max_steps:
            val = validate()
            elapsed, cpu = time.monotonic() - t0, time.process_time() - c0
            history.append(
                {
                    "step": step,
                    "loss": loss,
                    "fit": fit,
                    "bone": bone,
                    "val": val,
                    "seconds": round(elapsed, 1),
                    "cpu_seconds": round(cpu, 3),
                }
            )
            bar.set_postfix(loss=f"{loss:.3f}", val=f"{val:.3f}")
            if log:
                log(json.dumps(history[-1]))
            if val < best:
                best, stale = val, 0
                best_state = copy.deepcopy({k: v.cpu() for k, v in net.state_dict().items()})
                _save(model, best_state, config, history, step, best, (elapsed, cpu), out_dir)
            else:
                stale += 1
            counters = {"step": step, "best": best, "stale": stale, "elapsed": elapsed, "cpu": cpu}
            _checkpoint(ckpt, net, opt, best_state, history, rng, counters)
            if stale >= o.patience:
                stop = "early_stopping"
                break
            if elapsed > 60 * o.max_minutes:
                stop = "time_limit"
                break
    bar.close()
    elapsed, cpu = time.monotonic() - t0, time.process_time() - c0
    if best_state is None:
        best_state = {k: v.cpu() for k, v in net.state_dict().items()}
    net.load_state_dict(best_state)
    net.to("cpu").eval()
    config["training"]["stopped"] = stop
    config["training"]["val_rmse_mm"] = validation_rmse(model, parts["val"], o)
    _save(model, best_state, config, history, step, best, (elapsed, cpu), out_dir)
    model.path = out_dir
    return model


def _model_config(
    o, rep, markers, chains, centre_markers, reference, up, inputs, bidir, bone_w
) -> dict:
    """The saved model's configuration (``config.json``): what it fills and how it was
    built; ``training.split`` is added by the caller."""
    return {
        "format": FORMAT,
        "version": 1,
        "model": o.model,
        "representation": rep,
        "markers": markers,
        "chains": [list(c) for c in chains],
        "centre_markers": list(centre_markers),
        "reference_lengths": reference.tolist(),
        "units": "mm",
        "rate": o.rate,
        "window": o.window,
        "up_axis": up,
        "inputs": inputs,
        "decode": dict(DECODE) if rep == "bone" else {},
        "net": {
            "n_markers": len(markers),
            "width": o.width,
            "depth": o.depth,
            "bidirectional": bidir,
            "dropout": 0.0,
            "residual": inputs == "interp",
            "extra": {},
        },
        "training": {"options": asdict(o), "bone_loss": bone_w},
    }


def _normalise(net, sampler, n_markers: int, seed: int) -> None:
    """Set the network's input normalisation: per-marker mean and std of the visible
    samples of 64 (rotated) training chunks, sigma(X)."""
    torch = _torch()

    z_rng = np.random.default_rng(seed + 7)
    _, _, Xs, Ks = sampler.batch(z_rng, 64)
    flat, kflat = Xs.reshape(-1, n_markers, 3), Ks.reshape(-1, n_markers)
    mean = np.array(
        [
            flat[kflat[:, k], k].mean(axis=0) if kflat[:, k].any() else np.zeros(3)
            for k in range(n_markers)
        ]
    )
    std = np.array(
        [
            flat[kflat[:, k], k].std(axis=0) if kflat[:, k].any() else np.ones(3)
            for k in range(n_markers)
        ]
    )
    std = np.maximum(std, 1e-6 * max(std.max(), 1.0))
    net.mean.copy_(torch.tensor(mean.ravel(), dtype=torch.float32))
    net.std.copy_(torch.tensor(std.ravel(), dtype=torch.float32))


def _checkpoint(path, net, opt, best_state, history: list, rng, counters: dict) -> None:
    """Save what :func:`train` needs to resume (``resume=True``): the network, the
    optimiser, the best state, the history, the random state and ``counters`` (step,
    best, stale, elapsed, cpu)."""
    _torch().save(
        {
            "net": net.state_dict(),
            "opt": opt.state_dict(),
            **counters,
            "best_net": best_state,
            "history": json.dumps(history),
            "rng": json.dumps(rng.bit_generator.state),
        },
        path,
    )


def _save(model, state, config, history, step, best, times, out_dir) -> None:
    torch = _torch()
    config["training"].update(
        steps=step,
        best_val=best,
        seconds=round(times[0], 1),
        cpu_seconds=round(times[1], 3),
        threads=torch.get_num_threads(),
        history=history,
    )
    model.config = config
    live = model.net.state_dict()
    model.net.load_state_dict(state)
    save_model(model, out_dir)
    model.net.load_state_dict(live)


def validation_rmse(
    model: LstmModel, seqs: list[_Sequence], o: TrainOptions, seed: int = 123
) -> float | None:
    """RMSE (mm) over hidden samples of the validation sequences, at the model rate."""
    rng = np.random.default_rng(seed)
    weights = occlusion_weights(model.markers)
    sq, n = 0.0, 0
    for s in seqs:
        N = len(s.Y)
        if N < 16:
            continue
        fill = np.zeros(s.Y.shape[:2], dtype=bool)
        for _ in range(max(1, N // 100)):
            k = rng.choice(len(weights), p=weights)
            length = int(
                min(
                    N // 2,
                    np.exp(
                        rng.uniform(
                            np.log(max(1.0, o.min_gap_s * o.rate)), np.log(o.max_gap_s * o.rate)
                        )
                    ),
                )
            )
            a = rng.integers(1, N - length)
            fill[a : a + length, k] = True
        Y = np.where(fill[..., None], np.nan, s.Y)
        out = fill_positions(model, Y, fill, o.rate)
        sq += float(((out - s.Y)[fill] ** 2).sum())
        n += int(fill.sum())
    return None if n == 0 else float(np.sqrt(sq / (3 * n)))


def marker_set(template=None, which: str | None = None) -> tuple[list[str], list, list[str]]:
    """Markers, bone chains and centre markers to train on.

    Parameters
    ----------
    template : path or Template, optional
        A template whose ``chains`` define the bones; the CMU 41-marker set when omitted.
    which : str, optional
        Name of the template to use when the file holds several.
    """
    from mocapkit.fill.lstm._skeleton import CMU41_CENTRE, CMU41_CHAINS, CMU41_MARKERS

    if template is None:
        return list(CMU41_MARKERS), [list(c) for c in CMU41_CHAINS], list(CMU41_CENTRE)
    from mocapkit.template import Template, read_template

    templates = [template] if isinstance(template, Template) else read_template(template)
    if which is not None:
        templates = [t for t in templates if t.name == which]
        if not templates:
            raise MocapkitError(f"no template named {which!r}", path=str(template))
    t = templates[0]
    if not t.chains:
        raise MocapkitError(
            f"template {t.name!r} defines no bone chains (the LSTM's bones)",
            path=None if isinstance(template, Template) else str(template),
        )
    root = t.chains[0][0]
    centre = next((list(g) for g in t.rigid_groups if root in g), [])
    return list(t.marker_names), [list(c) for c in t.chains], centre
