"""Commands on regressor files: check-regressor, compose-regressor (fit-regressor has its
own parser, ``regressors.fitting.main_fit``)."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, EXIT_USAGE


def cmd_check_regressor(args: argparse.Namespace) -> int:
    from ..regressor_choice import check_regressor_file

    lines, ok = check_regressor_file(args.file, args.body_models, args.joint_set)
    print("\n".join(lines))
    return EXIT_OK if ok else EXIT_USAGE


def cmd_compose_regressor(args: argparse.Namespace) -> int:
    from ..regressor_choice import compose_regressor_file

    print("\n".join(compose_regressor_file(args.regressor, args.transfer, args.body_models,
                                           args.output, args.joint_set)))
    return EXIT_OK
