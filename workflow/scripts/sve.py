"""The runs of the speed-against-error study from the workflow config (``speed_vs_error:``): per
problem a ``base`` set of knobs and, per knob, the values to try one at a time (everything else at
the base). Pure Python (no Snakemake), used by ``workflow/rules/speed_vs_error.smk`` and the tests."""
import json


def _fmt(value):
    return str(value).replace("/", "_")


def run_tag(knob, value):
    """Name of one run: ``base`` or ``<knob>-<value>``, e.g. ``n_iter-1``."""
    return "base" if knob is None else f"{knob}-{_fmt(value)}"


def runs(section, variant):
    """{(problem, tag): knobs} of one variant (``quick`` | ``full``)."""
    if variant not in section.get("variants", {}):
        raise ValueError(f"speed_vs_error variant = {variant!r} is outside the allowed set: "
                         f"{' | '.join(section.get('variants', {}))}")
    out = {}
    for problem, spec in section["variants"][variant].items():
        base = dict(spec.get("base") or {})
        out[(problem, "base")] = base
        for knob, values in (spec.get("vary") or {}).items():
            for value in values:
                if base.get(knob) == value:
                    continue
                out[(problem, run_tag(knob, value))] = {**base, knob: value}
    return out


def cli_args(knobs):
    """``--set KEY=VALUE`` arguments of ``python -m solver validate``."""
    return " ".join(f"--set {k}={json.dumps(v)}" for k, v in sorted(knobs.items()))
