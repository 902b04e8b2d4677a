"""The ``tracker`` command line.

    tracker demo                                   synthesise a take, track it, evaluate
    tracker body [--urdf FILE]                     print the body model's summary
    tracker synth --motion walk --out take/        render a synthetic take (a shipped clip or a TRC)
    tracker track take/ --init init.trc --out result/
    tracker calibrate take/ --out body.urdf         fit the subject's shape to the take's silhouettes
    tracker batch sessions/ --out results/         every take under sessions/, on Dask (extra batch)
    tracker eval result/ --truth take/truth.trc
    tracker export result/ --format bvh|mot|osim|trc|c3d  BVH, OpenSim, markers
    tracker view / overlay                         (optional extra ``viz``)


Errors on bad input print one line naming the file, field or option and exit with status 2;
warnings print as ``warning: ...``. This module holds the entry point (``main``) and that error
reporting; the parser is built in ``tracker.cli.parser`` (which reads the defaults of the
tracking options from the option classes: SolverOptions, TrackerOptions, RunOptions, never
retyped), the commands run in ``tracker.cli.commands``.
"""

from __future__ import annotations

import sys
import warnings

from tracker.cli.parser import build_parser
from tracker.errors import OptionError, TrackerError

#: Command-line spelling of the option fields the CLI sets, for error messages.
OPTION_FLAGS = {
    "SolverOptions.method": "--method",
    "SolverOptions.max_iter": "--max-iter",
    "SolverOptions.samples_per_line": "--samples",
    "SolverOptions.loss": "--loss",
    "SolverOptions.loss_scale": "--loss-scale",
    "SolverOptions.prior": "--prior",
    "TrackerOptions.prediction": "--prediction",
    "RunOptions.workers": "--workers",
    "SynthOptions.noise_sigma": "--noise",
    "SynthOptions.clutter": "--clutter",
    "SynthOptions.seed": "--seed",
    "frames": "--frames",
    "cameras": "--cameras",
    "loop": "--loop",
}


def _format_warning(message, category, filename, lineno, line=None) -> str:
    """Warnings as one ``warning: ...`` line (no source file, no echoed code)."""
    return f"warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    formatwarning = warnings.formatwarning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            # formatting, not showing: whoever records warnings (pytest.warns) still sees them
            warnings.formatwarning = _format_warning
            return int(args.func(args) or 0)
    except OptionError as exc:
        flag = OPTION_FLAGS.get(exc.option, exc.option)
        print(
            f"tracker {args.command}: error: {flag} must be {exc.expected}, got {exc.got!r}", file=sys.stderr
        )
        return 2
    except TrackerError as exc:
        print(f"tracker {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the command writes or reads outside the typed checks
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"tracker {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tracker {args.command}: interrupted (outputs so far are complete)", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = formatwarning


if __name__ == "__main__":
    sys.exit(main())
