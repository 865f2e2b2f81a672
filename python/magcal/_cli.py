"""The ``magcal`` console command installed by ``pip install .``: the Rust
CLI's own ``main`` (built without the device subcommands; for those,
``cargo install --path crates/magcal-cli``)."""

from __future__ import annotations

import signal
import sys

from ._magcal import _cli_main


def main() -> None:
    """Runs ``magcal`` with ``sys.argv`` and exits with its code."""
    # Ctrl-C stops the command at once, as it stops the Rust binary (the
    # GIL is released while it runs, so Python's handler would wait).
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.stdout.flush()
    raise SystemExit(_cli_main(sys.argv))


if __name__ == "__main__":
    main()
