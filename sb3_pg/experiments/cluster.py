"""
``sb3-pg benchmark --ray ADDRESS``: the benchmark's runs as Ray tasks on a cluster.

Each (spec, seed) is one task of ``--cpus-per-run`` CPUs, on whichever node has room. A task
trains in a temporary folder of its node, exactly as a local run does (``sb3-pg train`` in a
process of its own), and returns the whole run folder, packed, which the driver unpacks into
``--out``: the nodes need no shared file system. Each ``result.json`` says where it ran (Ray node
id and hostname). A node lost mid-grid costs its runs in flight only: Ray runs those tasks again
on the nodes left (``max_retries``). With ``--checkpoint-freq``, a task sends each new
checkpoint of its run to the driver as it is taken (through a small actor), and a task started
again (after a lost node, or by the same command after the driver was killed) resumes from the
last one the driver has. A task that raises costs only its own run: the others go on and are
recorded, and the driver prints the failure's traceback and the command that retries it. The
store on the head holds one archive per unfinished run (its newest), and lets go of a run's
archive once the driver has its result.
"""

import io
import json
import shlex
import shutil
import socket
import sys
import tarfile
import tempfile
import threading
import traceback
from pathlib import Path
from typing import Any

from sb3_pg.zoo.checkpoints import POINTER
from sb3_pg.zoo.config import import_extra

#: How often a task looks for a new checkpoint of its run, and the driver for new checkpoints to write
POLL_SECONDS = 2.0
#: Times Ray starts a task again after its node was lost
MAX_RETRIES = 3


def import_ray() -> Any:
    """:raises UsageError: naming the extra, where Ray is not installed"""
    return import_extra("ray", '--ray needs Ray: pip install "ray>=2.61" (or pip install -e ".[ray]" in the sb3-pg checkout)')


def pack(folder: Path) -> bytes:
    """:return: ``folder``'s files as a gzipped tar, paths relative to it"""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as archive:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                archive.add(path, arcname=str(path.relative_to(folder)))
    return buffer.getvalue()


def _checkpoint_whole(data: bytes) -> bool:
    """:return: whether a packed run folder holds the whole checkpoint its pointer names (or has none)"""
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as archive:
        names = set(archive.getnames())
        pointers = [name for name in names if Path(name).name == POINTER]
        for pointer in pointers:
            extracted = archive.extractfile(pointer)
            assert extracted is not None
            try:
                folder = str(Path(pointer).parent / json.loads(extracted.read())["folder"])
            except (ValueError, KeyError):  # replaced mid-pack: the archive holds its size of the new file, cut short
                return False
            if not {f"{folder}/model.zip", f"{folder}/state.json"} <= names:
                return False
    return True


def pack_running(folder: Path, tries: int = 50) -> bytes | None:
    """
    :func:`pack` of a run folder while its run goes on: packed again until the archive holds the
    checkpoint its pointer names whole (a new one may replace it, and the old one go, mid-pack)
    :return: the archive, or ``None`` after ``tries`` tries
    """
    for _ in range(tries):
        try:
            data: bytes | None = pack(folder)
        except (OSError, tarfile.TarError):  # a file removed, or changed in size, while packing
            data = None
        if data is not None and _checkpoint_whole(data):
            return data
        threading.Event().wait(0.1)
    return None


def store_key(spec_label: str, seed: int) -> str:
    """:return: the name of a run's archive in the :class:`CheckpointStore`"""
    return f"{spec_label}|{seed}"


def unpack(data: bytes, folder: Path) -> None:
    """Replace ``folder`` by the packed one: unpacked beside it first, then swapped in by renames."""
    incoming = folder.with_name(folder.name + ".incoming")
    shutil.rmtree(incoming, ignore_errors=True)
    incoming.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as archive:
        archive.extractall(incoming, filter="data")
    outgoing = folder.with_name(folder.name + ".outgoing")
    shutil.rmtree(outgoing, ignore_errors=True)
    if folder.exists():
        folder.rename(outgoing)
    incoming.rename(folder)
    shutil.rmtree(outgoing, ignore_errors=True)


def recover(folder: Path) -> None:
    """Finish a swap a kill interrupted (:func:`unpack`): the folder back where it belongs."""
    outgoing = folder.with_name(folder.name + ".outgoing")
    if not folder.exists() and outgoing.exists():
        outgoing.rename(folder)
    shutil.rmtree(folder.with_name(folder.name + ".incoming"), ignore_errors=True)


class CheckpointStore:
    """A Ray actor holding, per run, the newest checkpointed run folder (packed) the driver has not written yet."""

    def __init__(self, latest: dict[str, bytes]):
        self.latest = dict(latest)
        self.unwritten: dict[str, bytes] = {}

    def keep(self, key: str, data: bytes) -> None:
        self.latest[key] = self.unwritten[key] = data

    def get(self, key: str) -> bytes | None:
        return self.latest.get(key)

    def take_unwritten(self) -> dict[str, bytes]:
        unwritten, self.unwritten = self.unwritten, {}
        return unwritten

    def forget(self, key: str) -> None:
        """The driver has the run's result: its archive is needed no more."""
        self.latest.pop(key, None)
        self.unwritten.pop(key, None)

    def held(self) -> int:
        """:return: the number of archives held"""
        return len(self.latest)


class CheckpointSender:
    """
    In the task: a thread that sends the run folder to the store whenever its checkpoint changes.
    An error in one round (a file changing under the packer, the store unreachable a moment) is
    kept in :attr:`errors` and printed, and the next round tries again: the thread never dies
    silently, leaving the driver with a stale checkpoint.
    """

    def __init__(self, ray: Any, store: Any, key: str, folder: Path, poll_seconds: float = POLL_SECONDS):
        self.ray, self.store, self.key, self.folder, self.poll_seconds = ray, store, key, folder, poll_seconds
        self.errors: list[str] = []
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "CheckpointSender":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        seen = None
        while not self._stop.wait(self.poll_seconds):
            try:
                seen = self._send_if_new(seen)
            except Exception:
                self.errors.append(traceback.format_exc())
                print(f"checkpoint sender of {self.key}: {self.errors[-1]}", file=sys.stderr, flush=True)

    def _send_if_new(self, seen: str | None) -> str | None:
        pointers = list(self.folder.glob(f"zoo/*/*/{POINTER}"))
        pointer = pointers[0].read_text() if pointers else None
        if pointer is None or pointer == seen:
            return seen
        data = pack_running(self.folder)
        if data is None:
            raise RuntimeError(f"no whole checkpoint of {self.folder} after repeated tries (files changing under the packer)")
        self.ray.get(self.store.keep.remote(self.key, data))
        self.sent += 1
        return pointer  # at least this one (a newer one taken mid-pack goes again next time)


def train_on_node(spec_text: str, seed: int, n_timesteps: int | None, checkpoint_freq: int, store: Any) -> dict[str, Any]:
    """
    The body of a run's Ray task: train in a temporary folder (from the driver's checkpoint, if it
    has one), note where it ran, :return: the result and the packed run folder
    """
    import ray

    from sb3_pg.experiments.runner import run_one
    from sb3_pg.experiments.specs import parse_spec, run_folder

    spec = parse_spec(spec_text)
    key = store_key(spec_text, seed)
    with tempfile.TemporaryDirectory(prefix="sb3pg-run-") as work:
        out = Path(work)
        folder = run_folder(out, spec, seed)
        start_from = ray.get(store.get.remote(key)) if store is not None else None
        if start_from is not None:
            unpack(start_from, folder)
        sender = CheckpointSender(ray, store, key, folder).start() if store is not None and checkpoint_freq > 0 else None
        try:
            result = run_one(out, spec, seed, n_timesteps, checkpoint_freq)
        finally:
            if sender is not None:
                sender.stop()
        if result:
            result.update(node_id=ray.get_runtime_context().get_node_id(), hostname=socket.gethostname())
            (folder / "result.json").write_text(json.dumps(result, indent=1))
        return {"result": result, "folder": pack(folder) if folder.exists() else b"",
                "sender_errors": sender.errors if sender is not None else []}


def retry_command(address: str, out: Path, spec_label: str, seed: int, n_timesteps: int | None, checkpoint_freq: int) -> str:
    """:return: the ``sb3-pg benchmark`` command that runs one (spec, seed) of a grid again"""
    command = ["sb3-pg", "benchmark", "--runs", spec_label, "--seeds", str(seed), "--out", str(out), "--ray", address]
    if n_timesteps is not None:
        command += ["-n", str(n_timesteps)]
    if checkpoint_freq:
        command += ["--checkpoint-freq", str(checkpoint_freq)]
    return shlex.join(command)


def run_on_ray(address: str, out: Path, jobs: list[tuple[Any, int]], n_timesteps: int | None, checkpoint_freq: int,
               cpus_per_run: float) -> list[dict[str, Any]]:
    """
    Run the unfinished jobs ``(spec, seed)`` as Ray tasks on the cluster at ``address`` (``auto``,
    ``HOST:PORT`` or ``ray://HOST:10001``), writing each finished run folder into ``out``.

    :return: the results of the runs this call finished
    """
    ray = import_ray()
    ray.init(address=address, log_to_driver=False)
    try:
        return _run_grid(ray, address, out, jobs, n_timesteps, checkpoint_freq, cpus_per_run)
    finally:
        ray.shutdown()


def _run_grid(ray: Any, address: str, out: Path, jobs: list[tuple[Any, int]], n_timesteps: int | None, checkpoint_freq: int,
              cpus_per_run: float) -> list[dict[str, Any]]:
    from sb3_pg.experiments.runner import done_line, failure_report
    from sb3_pg.experiments.specs import run_folder

    task = ray.remote(max_retries=MAX_RETRIES)(train_on_node)
    todo = []
    for spec, seed in jobs:
        folder = run_folder(out, spec, seed)
        recover(folder)
        if not (folder / "result.json").exists():
            todo.append((spec, seed, folder))
    # The checkpoints the driver holds, for the runs that have one
    held = {store_key(spec.label, seed): pack(folder) for spec, seed, folder in todo
            if checkpoint_freq > 0 and any(folder.glob(f"zoo/*/*/{POINTER}"))}
    store = None
    if checkpoint_freq > 0:
        # On the head node, which outlives the others
        store = ray.remote(num_cpus=0, resources={"node:__internal_head__": 0.001})(CheckpointStore).remote(held)
    folders = {store_key(spec.label, seed): folder for spec, seed, folder in todo}
    pending = {task.options(num_cpus=cpus_per_run).remote(spec.label, seed, n_timesteps, checkpoint_freq, store): (spec, seed)
               for spec, seed, _ in todo}
    finished, n_failed = [], 0
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_SECONDS)
        if store is not None:
            # The runs' new checkpoints, into --out as they come (not over a finished run)
            for key, data in ray.get(store.take_unwritten.remote()).items():
                if not (folders[key] / "result.json").exists():
                    unpack(data, folders[key])
        for ref in done:
            spec, seed = pending.pop(ref)
            try:
                answer = ray.get(ref)
            except Exception as error:  # the task raised (or Ray gave up on it): this run only
                n_failed += 1
                print(f"FAILED {spec.label} seed {seed}: its task raised; its traceback, from the node:\n{error}\nretry it with: "
                      f"{retry_command(address, out, spec.label, seed, n_timesteps, checkpoint_freq)}", flush=True)
                continue
            finally:
                if store is not None:
                    store.forget.remote(store_key(spec.label, seed))
            for message in answer.get("sender_errors", []):
                print(f"warning: {spec.label} seed {seed}: sending a checkpoint failed once (the next was tried):\n{message}",
                      file=sys.stderr, flush=True)
            if answer["folder"]:
                unpack(answer["folder"], run_folder(out, spec, seed))
            if answer["result"]:
                finished.append(answer["result"])
                print(f"done on {answer['result']['hostname']} ({answer['result']['node_id'][:8]}): "
                      f"{done_line(answer['result'], n_timesteps)}", flush=True)
            else:
                print(f"FAILED {spec.label} seed {seed}: {failure_report(run_folder(out, spec, seed) / 'stdout.txt')}",
                      flush=True)
    holding = ray.get(store.held.remote()) if store is not None else 0
    print(f"ray: {len(finished)} runs finished, {n_failed} failed; the checkpoint store holds {holding} archives",
          flush=True)
    return finished
