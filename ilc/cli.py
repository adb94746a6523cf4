"""ilc: iterative learning control of the inertia wheel inverted pendulum FMU.

Each sub-command lives in its own module, which defines
``add_parser(subparsers)`` and sets ``func`` on its parser.
"""

import argparse
import importlib
import sys

# module that registers each sub-command, in help order
COMMAND_MODULES = ["ilc.fmus", "ilc.demo", "ilc.run", "ilc.reproduce", "ilc.analyze"]


def build_parser():
    parser = argparse.ArgumentParser(prog="ilc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # module not written yet
                continue
            raise
        module.add_parser(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args) or 0
    except (ValueError, FileNotFoundError) as exc:
        print(f"ilc {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
