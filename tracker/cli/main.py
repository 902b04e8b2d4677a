"""The ``tracker`` command line.

    tracker demo                                   synthesise a take, track it, evaluate
    tracker body [--urdf FILE]                     print the body model's summary
    tracker synth --motion walk --out take/        render a synthetic take (a shipped clip or a TRC)
    tracker track take/ --init init.trc --out result/
    tracker calibrate take/ --out body.urdf         fit the subject's shape to the take's silhouettes
    tracker batch sessions/ --out results/         every take under sessions/, on Dask (extra batch)
    tracker eval result/ --truth take/truth.trc
    tracker export result/ --format bvh|mot|osim|trc|c3d  BVH, OpenSim, markers
    tracker cameras intrinsics|extrinsics DIR ...  calibrate the cameras from a board (tracker.cli.cameras)
    tracker view / overlay                         (optional extra ``viz``)


Errors on bad input print one line naming the file, field or option and exit with status 2;
warnings print as ``warning: ...``; an option field in an error is spelled as its flag
(``OPTION_FLAGS``). A reader that closes stdout early (``tracker eval ... | head -1``) ends the
command silently with status 141. A run that compiles the kernels (a cold Numba cache) says so
once (``tracker.cli.kernels``). This module holds the entry point (``main``) and that error
reporting; the parser is built in ``tracker.cli.parser`` (which reads the defaults of the
tracking options from the option classes: SolverOptions, TrackerOptions, RunOptions, never
retyped), the commands run in ``tracker.cli.commands``.
"""

from __future__ import annotations

import os
import sys
import warnings
from contextlib import nullcontext

from tracker.cli import kernels
from tracker.cli.parser import build_parser
from tracker.errors import OptionError, TrackerError

#: Command-line spelling of the option fields the CLI sets (tracker.cli.commands._run_options,
#: the synth, demo and batch arguments), for error messages: an OptionError the CLI reports
#: names the flag, never the option class's field.
OPTION_FLAGS = {
    "SolverOptions.method": "--method",
    "SolverOptions.max_iter": "--max-iter",
    "SolverOptions.sliding": "--no-sliding",
    "SolverOptions.samples_per_line": "--samples",
    "SolverOptions.loss": "--loss",
    "SolverOptions.loss_scale": "--loss-scale",
    "SolverOptions.prior": "--prior",
    "SolverOptions.silhouette_weight": "--silhouette-weight",
    "SolverOptions.keypoints": "--no-keypoints",
    "TrackerOptions.prediction": "--prediction",
    "TrackerOptions.limbs": "--no-limb-search",
    "EvidenceOptions.subpixel": "--paper-chamfer",
    "EvidenceOptions.exact_distances": "--fast-distances",
    "RunOptions.scale": "--no-scale",
    "RunOptions.use_masks": "--ignore-masks",
    "RunOptions.workers": "--workers",
    "RunOptions.keypoints_every": "--keypoints-every",
    "RunOptions.look_ahead": "--look-ahead",
    "RunOptions.evidence_process": "--look-ahead",
    "RunOptions.image_scale": "--image-scale",
    "RunOptions.silhouettes": "--silhouettes",
    "RunOptions.rate": "--rate",
    "RunOptions.calibrate": "--calibrate / --no-calibrate",
    "RunOptions.cameras": "--cameras",
    "RunOptions.camera_map": "--camera-map",
    "RunOptions.subject_near": "--subject-near",
    "RunOptions.init_up": "--init-up",
    "SynthOptions.noise_sigma": "--noise",
    "SynthOptions.clutter": "--clutter",
    "SynthOptions.seed": "--seed",
    "frames": "--frames",
    "cameras": "--cameras",
    "loop": "--loop",
    "chunk": "--chunk",
    "overlap": "--overlap",
    "init": "--init",
}


def _format_warning(message, category, filename, lineno, line=None) -> str:
    """Warnings as one ``warning: ...`` line (no source file, no echoed code)."""
    return f"warning: {message}\n"


def flag_of(option: str) -> str:
    """The command-line flag of an option field (``RunOptions.rate`` -> ``--rate``), else the
    name as given (already a flag, or a setting without one)."""
    return OPTION_FLAGS.get(option, option)


def _stdout_to_devnull() -> None:
    """After a reader closed our stdout (``tracker eval | head -1``): whatever is still
    buffered, and Python's flush at exit, go nowhere instead of raising again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # not a real file (a test's capture)
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives until exit
    finally:
        os.close(devnull)


def _stdout_closed() -> bool:
    """True when the reader of our stdout has gone (a BrokenPipeError can also come from another
    pipe: the evidence process's, a Dask worker's; that one is an error to report)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a real file: it cannot have broken
        return False
    try:
        import select

        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError):  # no poll (Windows): assume it was stdout
        return True


#: Exit status after a closed pipe: a process killed by SIGPIPE's (128 + 13), as git gives.
BROKEN_PIPE_STATUS = 141


def _caused_by_interrupt(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is in ``exc``'s chain of causes."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    formatwarning = warnings.formatwarning
    compiling = args.command in kernels.COMPILE_S
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            # formatting, not showing: whoever records warnings (pytest.warns) still sees them
            warnings.formatwarning = _format_warning
            if compiling or args.command == "batch":  # a LocalCluster's workers inherit it
                kernels.ensure_cache_dir()
            quiet = args.command == "demo" and args.quiet  # the demo's --quiet: the evaluation only
            with kernels.compile_note(args.command) if compiling and not quiet else nullcontext():
                status = int(args.func(args) or 0)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return status
    except BrokenPipeError as exc:
        if not _stdout_closed():
            print(f"tracker {args.command}: error: {exc.strerror or exc} (a pipe to another process)",
                  file=sys.stderr)  # fmt: skip
            return 2
        _stdout_to_devnull()
        return BROKEN_PIPE_STATUS
    except OptionError as exc:
        print(
            f"tracker {args.command}: error: {flag_of(exc.option)} must be {exc.expected}, got {exc.got!r}",
            file=sys.stderr,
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
    except SystemError as exc:
        # Ctrl-C inside a C extension's callback (Numba loading a cached kernel) comes out as a
        # SystemError whose cause is the KeyboardInterrupt: an interrupt all the same
        if not _caused_by_interrupt(exc):
            raise
        print(f"tracker {args.command}: interrupted (outputs so far are complete)", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = formatwarning


if __name__ == "__main__":
    sys.exit(main())
