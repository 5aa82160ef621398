"""``ss2d server start|serve|status|stop|env``: the project's local Prefect server and the
process that serves its deployments.

- ``start``: ``prefect server start`` on 127.0.0.1 (SQLite under ``PREFECT_HOME``, default
  ``<repo>/.prefect``, analytics off), detached, logs in ``$PREFECT_HOME/server.log``; returns
  once ``/api/health`` answers (not after a sleep). Prints the ``PREFECT_API_URL`` to export.
- ``serve``: ``python -m flows.serving`` with that URL; ``--detach`` runs it in the background
  (logs in ``$PREFECT_HOME/serve.log``). ``--warehouse W`` (default ``$SS2D_WAREHOUSE``, else
  ``<repo>/warehouse``; made absolute here) is the served warehouse: every deployment's default
  ``warehouse_root`` (``flows.deployments``), so the cron, a manual ``prefect deployment run``
  and a triggered run use W unless told otherwise. It is a setting of the serve process,
  recorded beside its pid (``$PREFECT_HOME/serve.warehouse``), never in a warehouse.
- ``stop``: stops the serve process, then the server (SIGTERM to its process group, a second
  SIGTERM since a Prefect runner ignores its first, SIGKILL after ``--timeout``).
- ``status``: health, process ids and the served warehouse. ``env``: the shell lines to export.

``ensure_api`` is how a command that runs a flow directly (``ss2d ingest``) finds its API: the
``PREFECT_API_URL`` configured, else the project's server when it is healthy (the URL ``start``
recorded in ``$PREFECT_HOME/server.url``), else Prefect's temporary server, given
``START_TIMEOUT_S`` to start (``PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS`` overrides;
Prefect's own default, 20 s, is too short on a loaded 2-core machine). One that does not start
is one line naming the fix (``ss2d server start``), exit code 2.

Examples
--------
>>> api_url("127.0.0.1", 4200)
'http://127.0.0.1:4200/api'
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

from pipeline import options
from pipeline.errors import UsageError
from pipeline.paths import ENV_ROOT, REPO_ROOT, Warehouse

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 4200
START_TIMEOUT_S = 180.0


def prefect_home() -> Path:
    return Path(os.environ.get("PREFECT_HOME") or REPO_ROOT / ".prefect").resolve()


def api_url(host: str, port: int) -> str:
    return f"http://{host}:{port}/api"


def server_env(host: str, port: int) -> dict[str, str]:
    """Environment of every process that talks to the project's server."""
    env = dict(os.environ)
    env.update(PREFECT_HOME=str(prefect_home()), PREFECT_API_URL=api_url(host, port),
               PREFECT_SERVER_ANALYTICS_ENABLED="false", DO_NOT_TRACK="1",
               PREFECT_SERVER_API_HOST=host, PREFECT_SERVER_API_PORT=str(port))
    return env


def healthy(url: str, timeout: float = 2.0) -> bool:
    try:
        with urllib.request.urlopen(url.rstrip("/") + "/health", timeout=timeout) as r:
            return r.status == 200
    except (urllib.error.URLError, OSError, ValueError):
        return False


def wait_healthy(url: str, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if healthy(url):
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.25)
    return False


#: deployments ``serve --detach`` waits for before it returns
SERVED_NAMES = ("ingest/batch", "retrain/nightly")


def wait_deployments(url: str, timeout: float, proc: subprocess.Popen | None = None,
                     parameters: dict | None = None) -> bool:
    """Until the served deployments are registered (so ``prefect deployment run`` finds them)
    with ``parameters`` among their defaults (not a registration left by an earlier serve of
    another warehouse)."""
    deadline = time.monotonic() + timeout
    todo = list(SERVED_NAMES)
    while todo and time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"{url.rstrip('/')}/deployments/name/{todo[0]}", timeout=2.0) as r:
                got = (json.loads(r.read()).get("parameters") or {}) if r.status == 200 else None
            if got is not None and all(got.get(k) == v for k, v in (parameters or {}).items()):
                todo.pop(0)
                continue
        except (urllib.error.URLError, OSError, ValueError):
            pass
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.25)
    return not todo


#: Prefect's setting for the temporary server's startup wait (prefect 3.x)
ENV_EPHEMERAL_TIMEOUT = "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"


def _url_file() -> Path:
    return prefect_home() / "server.url"


def project_server_url() -> str:
    """The URL of the server ``ss2d server start`` started (recorded while it runs), else the
    default one (``SS2D_PREFECT_PORT`` or 4200 on 127.0.0.1)."""
    try:
        if _read_pid("server") is not None:
            return _url_file().read_text().strip()
    except OSError:
        pass
    return api_url(DEFAULT_HOST, int(os.environ.get("SS2D_PREFECT_PORT", DEFAULT_PORT)))


def ensure_api(timeout_s: float | None = None) -> tuple[str, str]:
    """(API URL, "configured" | "project" | "temporary") for a flow run in this process; starts
    Prefect's temporary server when neither a configured API nor the project's server answers.
    A temporary server that does not start in time is a ``UsageError`` (one line, the fix)."""
    from prefect.settings import PREFECT_API_URL

    url = PREFECT_API_URL.value()
    if url:
        return url, "configured"
    url = project_server_url()
    if healthy(url):
        return url, "project"
    if timeout_s is None:
        raw = os.environ.get(ENV_EPHEMERAL_TIMEOUT)
        try:
            timeout_s = options.SECONDS.parse(raw) if raw else START_TIMEOUT_S
        except ValueError as exc:
            raise UsageError(f"{ENV_EPHEMERAL_TIMEOUT} {exc}") from None
    server = _temporary_server()
    try:
        server.start(timeout=max(1, round(timeout_s)))
    except Exception as exc:  # Prefect raises RuntimeError("Timed out while attempting ...")
        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"Prefect's temporary server did not start within {timeout_s:.0f} s ({first})",
                         fix="start the project's server once with `ss2d server start` and run again "
                             f"(or allow it longer: {ENV_EPHEMERAL_TIMEOUT}=SECONDS)") from None
    return server.api_url, "temporary"


@contextlib.contextmanager
def flow_api(command: str):
    """The API for a flow run in this process (``ensure_api``), as the current setting while the
    block runs; says on stderr when the run is recorded on the project's server."""
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")  # a throw-away server must not phone home
    from prefect.settings import PREFECT_API_URL, temporary_settings

    url, kind = ensure_api()
    if kind == "project":
        print(f"{command}: recording the run on the project's Prefect server at {url}", file=sys.stderr)
    with temporary_settings(updates={PREFECT_API_URL: url} if kind == "project" else {}):
        yield url, kind


def _temporary_server():
    """Prefect's temporary server (``SubprocessASGIServer``), started shielded from SIGINT
    (``flows.signals``): a Ctrl-C does not stop it under the interrupted flow, which then records
    its state; this process stops it (SIGTERM) at exit, as before."""
    from prefect.server.api.server import SubprocessASGIServer

    from flows.signals import sigint_shielded

    class Shielded(SubprocessASGIServer):
        def _run_uvicorn_command(self):
            with sigint_shielded():
                return super()._run_uvicorn_command()

    return Shielded()


def _pid_file(name: str) -> Path:
    return prefect_home() / f"{name}.pid"


def _read_pid(name: str) -> int | None:
    try:
        pid = int(_pid_file(name).read_text().strip())
    except (OSError, ValueError):
        return None
    try:
        os.kill(pid, 0)
    except OSError:
        return None
    return pid


def _warehouse_file() -> Path:
    return prefect_home() / "serve.warehouse"


def recorded_warehouse() -> str | None:
    """The warehouse the running serve process serves (as ``ss2d server serve`` recorded it),
    None when no serve process runs (or one started without the record)."""
    if _read_pid("serve") is None:
        return None
    try:
        return _warehouse_file().read_text().strip() or None
    except OSError:
        return None


def _spawn(name: str, cmd: list[str], env: dict[str, str]) -> subprocess.Popen:
    home = prefect_home()
    home.mkdir(parents=True, exist_ok=True)
    log = open(home / f"{name}.log", "ab")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            cwd=str(REPO_ROOT), start_new_session=True)
    _pid_file(name).write_text(str(proc.pid))
    return proc


def _signal(pid: int, sig: int) -> None:
    """``sig`` to the process group ``pid`` leads (what ``_spawn`` starts), else to ``pid`` alone
    (a foreground ``ss2d server serve`` run inside another process's group)."""
    if os.getpgid(pid) == pid:
        os.killpg(pid, sig)
    else:
        os.kill(pid, sig)


def _stop(name: str, timeout: float) -> bool:
    """SIGTERM the process group we started, again after a moment, SIGKILL at the deadline."""
    pid = _read_pid(name)
    if pid is None:
        _pid_file(name).unlink(missing_ok=True)
        return False
    deadline = time.monotonic() + timeout
    sent = 0
    while time.monotonic() < deadline:
        try:
            if sent < 2:
                _signal(pid, signal.SIGTERM)
                sent += 1
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(1.0)
    else:
        try:
            _signal(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    # reap when it is our child, wait until it is gone otherwise
    for _ in range(50):
        try:
            os.kill(pid, 0)
            time.sleep(0.1)
        except ProcessLookupError:
            break
    _pid_file(name).unlink(missing_ok=True)
    return True


def start(args) -> int:
    url = api_url(args.host, args.port)
    if healthy(url):
        print(f"server already healthy at {url}")
    else:
        env = server_env(args.host, args.port)
        cmd = [sys.executable, "-m", "prefect", "server", "start", "--host", args.host, "--port", str(args.port),
               "--log-level", "WARNING", "--analytics-off"] + (["--no-services"] if args.no_services else [])
        proc = _spawn("server", cmd, env)
        t0 = time.monotonic()
        if not wait_healthy(url, args.timeout, proc):
            print(f"server did not become healthy at {url} within {args.timeout:.0f} s; "
                  f"see {prefect_home() / 'server.log'}", file=sys.stderr)
            _stop("server", 10)
            return 1
        _url_file().write_text(url + "\n")
        print(f"server healthy at {url} after {time.monotonic() - t0:.1f} s (pid {proc.pid}, "
              f"PREFECT_HOME={prefect_home()})")
    print(f"export PREFECT_API_URL={url}")
    return 0


def serve(args) -> int:
    root = str(Warehouse.at(args.warehouse).resolved().root)
    pid = _read_pid("serve")
    if pid is not None:
        running = recorded_warehouse()
        if running is not None and running != root:
            raise UsageError(f"serve is already running (pid {pid}) for the warehouse {running}",
                             fix=f"stop it first (ss2d server stop), then ss2d server serve --warehouse {root}")
        print(f"serve already running (pid {pid}, warehouse {running or 'not recorded'})")
        return 0
    url = os.environ.get("PREFECT_API_URL") or api_url(args.host, args.port)
    if not wait_healthy(url, args.timeout):
        print(f"no healthy Prefect server at {url}: run `ss2d server start` first", file=sys.stderr)
        return 1
    from flows.deployments import warehouse_parameters

    env = server_env(args.host, args.port)
    env.update(PREFECT_API_URL=url, **{ENV_ROOT: root})  # flows.serving makes it every deployment's default
    cmd = [sys.executable, "-m", "flows.serving"]
    if args.detach:
        proc = _spawn("serve", cmd, env)
        _warehouse_file().write_text(root + "\n")
        if not wait_deployments(url, args.timeout, proc, warehouse_parameters(root)):
            print(f"deployments not registered within {args.timeout:.0f} s; see {prefect_home() / 'serve.log'}",
                  file=sys.stderr)
            return 1
        print(f"serving deployments against {url} for the warehouse {root} "
              f"(pid {proc.pid}, log {prefect_home() / 'serve.log'})")
        return 0
    # foreground (Ctrl-C stops it): this process becomes the serve process, so its pid is the one
    prefect_home().mkdir(parents=True, exist_ok=True)
    _pid_file("serve").write_text(str(os.getpid()))
    _warehouse_file().write_text(root + "\n")
    print(f"serving deployments against {url} for the warehouse {root}", flush=True)
    os.execve(sys.executable, cmd, env)


def stop(args) -> int:
    stopped_serve = _stop("serve", args.timeout)
    _warehouse_file().unlink(missing_ok=True)
    stopped_server = _stop("server", args.timeout)
    if stopped_server:
        _url_file().unlink(missing_ok=True)
    print(f"serve: {'stopped' if stopped_serve else 'not running'}; "
          f"server: {'stopped' if stopped_server else 'not running'}")
    return 0


def status(args) -> int:
    url = os.environ.get("PREFECT_API_URL") or api_url(args.host, args.port)
    info = {"api_url": url, "healthy": healthy(url), "server_pid": _read_pid("server"),
            "serve_pid": _read_pid("serve"), "served_warehouse": recorded_warehouse(),
            "prefect_home": str(prefect_home())}
    print(json.dumps(info, indent=2))
    return 0 if info["healthy"] else 1


def env(args) -> int:
    print(f"export PREFECT_HOME={prefect_home()}")
    print(f"export PREFECT_API_URL={api_url(args.host, args.port)}")
    print("export PREFECT_SERVER_ANALYTICS_ENABLED=false")
    return 0


def register(sub) -> None:
    p = sub.add_parser("server", help="local Prefect server and the process serving the deployments")
    ssub = p.add_subparsers(dest="server_command", required=True)
    for name, fn, helptext in (("start", start, "start the Prefect server (detached), wait for /api/health"),
                               ("serve", serve, "serve the deployments of flows/deployments.py"),
                               ("stop", stop, "stop the serve process and the server"),
                               ("status", status, "health, process ids and the served warehouse"),
                               ("env", env, "print the environment lines to export")):
        q = ssub.add_parser(name, help=helptext)
        q.add_argument("--host", default=DEFAULT_HOST)
        q.add_argument("--port", type=options.PORT.arg(), default=int(os.environ.get("SS2D_PREFECT_PORT", DEFAULT_PORT)))
        q.add_argument("--timeout", type=options.SECONDS.arg(), default=START_TIMEOUT_S if name != "stop" else 30.0,
                       help="seconds (default %(default)s)")
        if name == "start":
            q.add_argument("--no-services", action="store_true", help="API only (no scheduler services)")
        if name == "serve":
            q.add_argument("--detach", action="store_true", help="run in the background")
            q.add_argument("--warehouse", help="the served warehouse: every deployment's default warehouse_root "
                                               f"(default ${ENV_ROOT} or <repo>/warehouse)")
        q.set_defaults(func=fn)
