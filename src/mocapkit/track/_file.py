"""Label one file as ``mocapkit label`` does: read, label, log, write, report.

The command line and :mod:`mocapkit.batch` both call :func:`label_file`, so a batch
output is the single-file command's output. Its keyword arguments are named as the
command's options (``--forward-only`` is ``forward_only``), which lets callers pass
options through by name.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from mocapkit.errors import MocapkitError
from mocapkit.template import Template
from mocapkit.track._relearn import LEARNED_STRETCH_MM

__all__ = ["label_file", "read_label_templates"]

_ADAPT = {"auto": None, "yes": True, "no": False}


def read_label_templates(paths: Sequence[str | os.PathLike]) -> list[Template]:
    """Templates of ``-t`` files; a labeled C3D/TRC trial gives templates learned from it.

    Parameters
    ----------
    paths : sequence of path
        Template files (any format :func:`~mocapkit.template.read_template` reads) or
        labeled ``.c3d`` / ``.trc`` trials.

    Returns
    -------
    list of Template

    Raises
    ------
    MocapkitError
        A template without links (labeling needs link lengths).
    """
    from mocapkit.io import read
    from mocapkit.template import build_template, read_template

    out: list[Template] = []
    for path in paths:
        if str(path).lower().endswith((".c3d", ".trc")):
            out += build_template(read(path))
        else:
            out += read_template(path)
    for t in out:
        if not t.links:
            raise MocapkitError(
                f"template {t.name!r} has no links: labeling needs link "
                "lengths (build one with `mocapkit template build`)"
            )
    return out


def labeler_options(
    model: str = "cv", acceleration: float | None = None, budget: int | None = None
) -> dict:
    """Keyword arguments of :func:`~mocapkit.track.label` for the tracker options."""
    opts: dict = {"model": model}
    if acceleration is not None:
        opts["acceleration"] = acceleration
    if budget is not None:
        opts["identify_options"] = {"budget": budget}
    return opts


def label_file(
    input: str | os.PathLike,
    output: str | os.PathLike,
    template: Sequence[str | os.PathLike],
    *,
    subjects: int = 1,
    forward_only: bool = False,
    adapt: str = "auto",
    calibrate: str = "auto",
    save_template: str | os.PathLike | None = None,
    model: str = "cv",
    acceleration: float | None = None,
    budget: int | None = None,
    rate: float | None = None,
    units: str = "mm",
    progress: bool = True,
) -> dict:
    """Label a file and write the labeled trial, as ``mocapkit label`` does.

    Parameters
    ----------
    input : path
        C3D/TRC trajectories (labeled or not) or point-cloud text.
    output : path
        Labeled C3D/TRC, written atomically.
    template : sequence of path
        Template files, or labeled trials to learn them from
        (:func:`read_label_templates`).
    subjects : int
        Instances of each template.
    forward_only : bool
        No backward pass.
    adapt : {"auto", "yes", "no"}
        Calibrate a template learned on another subject to this one by its plates
        (when the reference-pose calibration is not used).
    calibrate : {"auto", "yes", "no"}
        Label by the template's reference pose, learning this subject's geometry pass
        after pass (:func:`~mocapkit.track.label`'s ``calibrate``); auto: when the
        template's own link ranges do not fit the trial.
    save_template : path, optional
        Write the template learned from the labeled output here (for the subject's
        other trials).
    model, acceleration, budget
        Kalman motion model, reachable acceleration (m/s^2), identification search
        nodes (see :func:`~mocapkit.track.label`).
    rate, units
        Of a point-cloud text input (which stores neither: the rate is required).
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    dict
        :meth:`~mocapkit.track.LabelResult.report` with ``input`` and ``output``.
    """
    from mocapkit.io import read, write
    from mocapkit.template import templates_toml
    from mocapkit.track._labeler import label

    for name, value in (("adapt", adapt), ("calibrate", calibrate)):
        if value not in _ADAPT:
            raise MocapkitError(f"{name} must be one of auto, yes, no; got {value!r}")
    trial = read(input, rate=rate, units=units)
    templates = read_label_templates(template)
    res = label(
        trial,
        templates,
        subjects,
        backward=not forward_only,
        progress=progress,
        adapt=_ADAPT[adapt],
        calibrate=_ADAPT[calibrate],
        **labeler_options(model, acceleration, budget),
    )
    out = res.to_trial(like=trial)
    out.add_log(
        "label",
        input=str(input),
        templates=[t.name for t in templates],
        instances=subjects,
        rf=res.rf,
        swaps_repaired=len(res.swaps),
        # rigid templates given a reference pose learned from this trial
        reference_learned=res.stats.get("reference_learned", {}),
        # templates of another subject calibrated to this one
        adapted=res.stats.get("adapted", {}),
        # labeled by the reference pose, the subject's geometry learned pass by pass
        calibrated="calibrated" in res.stats,
    )
    # the templates labeled with travel in a C3D output (MOCAPKIT:TEMPLATE): viewers draw
    # their links
    out.source["mocapkit_template"] = templates_toml(res.templates)
    write(out, output)
    report = res.report()
    report.update(input=str(input), output=str(output))
    if save_template is not None:
        report["saved_template"] = _save_template(out, templates, save_template)
    return report


def _save_template(labeled, templates: list[Template], path) -> str:
    """Learn the subject's template from a labeled output and write it (atomically)."""
    from mocapkit.template import build_template, write_template

    # links chosen on this motion, not the template's; ranges a little wider than the
    # frames labeled (the subject's other trials hold other poses)
    learned = build_template(labeled, stretch=LEARNED_STRETCH_MM)
    write_template(learned, path)
    return str(path)
