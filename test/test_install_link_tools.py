"""scripts/install_link_tools.sh (run by make setup and make test): silent when ip, tc and nft are
there, one line and no failure when they are missing and cannot be installed."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "install_link_tools.sh"


def test_with_the_tools_on_path_it_says_nothing() -> None:
    if not all(shutil.which(tool) for tool in ("ip", "tc", "nft")):
        pytest.skip("ip, tc or nft is not installed here")
    result = subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True, timeout=60)
    assert (result.returncode, result.stdout, result.stderr) == (0, "", "")


def test_where_they_cannot_be_installed_it_says_so_in_one_line_and_does_not_fail() -> None:
    if os.geteuid() != 0 or shutil.which("runuser") is None:
        pytest.skip("needs root and runuser to run the script as another user")
    result = subprocess.run(  # an unprivileged user whose PATH has none of the three (they are in /usr/sbin)
        ["runuser", "-u", "nobody", "--", "env", "PATH=/usr/bin:/bin", "bash", str(SCRIPT)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0 and result.stdout == ""
    assert result.stderr.splitlines() == [
        "[setup] warning: iproute2 nftables missing and not installable here (needs root and apt-get): "
        "the two-host link tests will skip"
    ]
