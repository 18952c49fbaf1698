"""The ``mocap-pipeline`` command line.

Exit codes: 0 success; 1 a failed check, (with ``--strict``) a skipped input, or a run
the environment stopped (a killed worker process, a full disk: rerun to resume); 2 a
usage or config error. Every error is one line on stderr, never a traceback.

``parser`` builds the arguments; the commands live in ``making`` (run, demo, h36m,
3dhp-test, 3dhp-train, init-config), ``reading`` (validate, schema, inspect, report,
preview, export) and ``regressor_tools`` (check-regressor, compose-regressor).
"""

from __future__ import annotations

import logging
import os
import sys
import warnings

from ..errors import PipelineError, RunFailure, SyntheticDataWarning
from .common import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from .making import (
    cmd_3dhp,
    cmd_3dhp_train,
    cmd_demo,
    cmd_h36m,
    cmd_init_config,
    cmd_run,
    demo_config_text,
)
from .parser import build_parser
from .reading import (
    cmd_export,
    cmd_inspect,
    cmd_preview,
    cmd_report,
    cmd_schema,
    cmd_validate,
    inspect_text,
    validation_report,
)
from .regressor_tools import cmd_check_regressor, cmd_compose_regressor

__all__ = ["EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "demo_config_text", "inspect_text", "main",
           "validation_report"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["fit-regressor"]:
        from ..regressors.fitting import main_fit

        return _guard(lambda: main_fit(argv[1:]))
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    handler = {"run": cmd_run, "demo": cmd_demo, "validate": cmd_validate,
               "inspect": cmd_inspect, "h36m": cmd_h36m, "report": cmd_report,
               "preview": cmd_preview, "3dhp-test": cmd_3dhp, "3dhp-train": cmd_3dhp_train,
               "schema": cmd_schema, "check-regressor": cmd_check_regressor,
               "init-config": cmd_init_config, "compose-regressor": cmd_compose_regressor,
               "export": cmd_export}[args.command]
    with warnings.catch_warnings():  # the commands say it in one line (note_synthetic)
        warnings.simplefilter("ignore", SyntheticDataWarning)
        return _guard(lambda: handler(args))


def _guard(fn) -> int:
    try:
        code = int(fn() or 0)
        sys.stdout.flush()  # here, not at exit: a closed pipe is then caught below
        return code
    except BrokenPipeError:  # `... | head` closed the pipe: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except RunFailure as exc:  # the environment, not the user: a killed worker, a full disk
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except PipelineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
