"""The `mtd` command's entry point: a Ctrl-C while its modules load (seconds on a busy host) is one line too."""

import sys


def main():
    try:
        from mtd_bringup.cli import main as cli_main
    except KeyboardInterrupt:
        print('mtd: interrupted', file=sys.stderr)
        return 130
    return cli_main()
