"""`python -m dexroam_train.export <checkpoint> <out>`: training checkpoint -> deployment bundle.

The bundle's layout and checks: `dexroam_train.deploy.export`. A bad command line or a checkpoint
that cannot be exported is one line on stderr and exit status 2.
"""

from __future__ import annotations

from dexroam_train.cli import OneLineParser, fail
from dexroam_train.deploy.export import export_bundle
from dexroam_train.policies.bundle import BundleError


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(
        prog="python -m dexroam_train.export",
        description="Training checkpoint -> deployment bundle.",
    )
    parser.add_argument(
        "checkpoint", help="pretrained_model/ dir, checkpoints/<step>/, or a run directory"
    )
    parser.add_argument("out", help="bundle directory to write (must not exist unless --overwrite)")
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--no-check", action="store_true", help="skip the load-and-infer check")
    parser.add_argument(
        "--check-device", default=None, help="device of the check (default: cuda if available)"
    )
    args = parser.parse_args(argv)
    from dexroam_train.console import quiet_known_warnings

    quiet_known_warnings()  # before torch / LeRobot are imported (dexroam_train/console.py: which, why)
    try:
        s = export_bundle(
            args.checkpoint,
            args.out,
            args.overwrite,
            check=not args.no_check,
            check_device=args.check_device,
        )
    except BundleError as e:
        fail(f"error: {e}")
    total = sum(f["bytes"] for f in s.files.values())
    print(
        f"wrote bundle {s.bundle}: {s.policy_type}, horizon {s.horizon}, "
        f"{s.n_parameters:,} parameters, action_mode {s.action_mode}, "
        f"{len(s.files)} files, {total / 2**20:.1f} MiB"
    )


if __name__ == "__main__":
    main()
