"""`mocapkit train`: training a gap-filling LSTM."""

from __future__ import annotations

import sys

from mocapkit.cli._common import _print_json, write_report


# -- train: `mocapkit train DATA... --model lstm|bilstm|raw-lstm -o MODEL_DIR` ---------------
def _train(args) -> int:
    from mocapkit.fill.lstm._train import TrainOptions, marker_set, train

    markers, chains, centre = marker_set(args.template, args.template_name)
    opts = TrainOptions(
        model=args.model,
        width=args.width,
        depth=args.depth,
        rate=args.rate,
        chunk=args.chunk,
        window=args.window,
        batch=args.batch,
        lr=args.lr,
        noise=args.noise,
        bone_loss=args.bone_loss,
        inputs=args.inputs,
        max_steps=args.steps,
        max_minutes=args.minutes,
        eval_every=args.eval_every,
        patience=args.patience,
        val_fraction=args.val_fraction,
        test_fraction=args.test_fraction,
        group=args.group,
        seed=args.seed,
        device=args.device,
        threads=args.threads,
    )
    model = train(
        args.data,
        args.output,
        chains,
        markers,
        centre,
        opts,
        resume=args.resume,
        log=(lambda line: print(line, file=sys.stderr)) if args.verbose else None,
    )
    t = model.config["training"]
    summary = {
        "model": args.output,
        "steps": t["steps"],
        "seconds": t["seconds"],
        "cpu_seconds": t["cpu_seconds"],
        "threads": t["threads"],
        "stopped": t["stopped"],
        "best_val": t["best_val"],
        "val_rmse_mm": t["val_rmse_mm"],
    }
    _print_json(summary)
    write_report(model.config["training"], args.report)
    return 0


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train a gap-filling LSTM on complete captures")
    p.add_argument("data", nargs="+", help="training captures (C3D/TRC)")
    p.add_argument("-o", "--output", required=True, help="model directory to write")
    p.add_argument(
        "--model",
        choices=["lstm", "bilstm", "raw-lstm"],
        default="bilstm",
        help="seed LSTM on bone features, bidirectional one, or raw baseline",
    )
    p.add_argument(
        "--template",
        help="template file whose chains define the bones (default: the CMU 41-marker set)",
    )
    p.add_argument("--template-name", help="which template of the file")
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--depth", type=int, default=2)
    p.add_argument("--rate", type=float, default=60.0, help="model frame rate (Hz)")
    p.add_argument("--chunk", type=int, default=192, help="training sequence length (frames)")
    p.add_argument("--window", type=int, default=384, help="inference window (frames)")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--noise", type=float, default=0.3, help="input noise, in s.d. (Eq. 7)")
    p.add_argument("--bone-loss", type=float, default=None, help="bone-length loss weight")
    p.add_argument(
        "--inputs",
        choices=["zero", "interp"],
        default=None,
        help="hidden inputs: zero (default) or interpolated with residual output",
    )
    p.add_argument("--steps", type=int, default=3000, help="maximum training steps")
    p.add_argument("--minutes", type=float, default=25.0, help="wall-clock limit")
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--patience", type=int, default=6)
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--test-fraction", type=float, default=0.2)
    p.add_argument(
        "--group",
        type=float,
        default=0.0,
        help="share of training chunks that also lose 3-30 markers together",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", help="auto (GPU if present), cpu or cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--resume", action="store_true", help="continue from checkpoint.pt")
    p.add_argument("--report", help="write the training record as JSON")
    p.add_argument("-v", "--verbose", action="store_true", help="one line per evaluation")
    p.set_defaults(func=_train)
