"""A throwaway PostgreSQL server for the distributed-tuning test: a new cluster in a temporary
folder, listening on a Unix socket only (no TCP), stopped when the test ends."""

import glob
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest


def _server_binaries() -> Path | None:
    found = shutil.which("initdb")
    if found:
        return Path(found).resolve().parent
    # Debian keeps the server's programs out of PATH
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(candidates[-1]).parent if candidates else None


@contextmanager
def postgres_server(port: int = 54329):
    """
    :param port: the port number in the socket's name (no TCP port is opened)
    :return: (yields) an SQLAlchemy URL of the server's ``postgres`` database
    """
    binaries = _server_binaries()
    if binaries is None:
        message = "PostgreSQL server not installed (apt-get install postgresql; .ci/run installs it)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    # Not under pytest's tmp_path: that is private to root, and the server runs as postgres
    folder = Path(tempfile.mkdtemp(prefix="sb3pg-postgres-"))
    data, socket_dir = folder / "data", folder / "socket"
    socket_dir.mkdir(parents=True)
    # The server refuses to run as root: run it as the postgres user the Debian package creates
    as_user = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    if as_user:
        shutil.chown(folder, "postgres")
        shutil.chown(socket_dir, "postgres")
    run = lambda *cmd: subprocess.run([*as_user, *cmd], check=True, capture_output=True, text=True, timeout=120)  # noqa: E731
    run(str(binaries / "initdb"), "-D", str(data), "-A", "trust", "-U", "sb3pg")
    options = f"-k {socket_dir} -p {port} -c listen_addresses=''"
    run(str(binaries / "pg_ctl"), "-D", str(data), "-o", options, "-l", str(folder / "server.log"), "-w", "start")
    try:
        yield f"postgresql+psycopg2://sb3pg@/postgres?host={socket_dir}&port={port}"
    finally:
        run(str(binaries / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(folder, ignore_errors=True)
