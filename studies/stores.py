"""Where studies keep their results: Optuna storages and MLflow tracking stores.

Every command opens its stores through this module, so that the rules hold everywhere:

- a command that only reads (export, pareto, report, dashboard) opens with
  ``create=False`` and never creates a database or a folder;
- an unreachable server is a one-line :class:`StudyError` within ``CONNECT_TIMEOUT_S``,
  never a hang;
- a URL is shown or stored only through :func:`mask_url`, which hides its password;
- a local store the user names (``--storage``, ``--tracking-uri``, a spec's ``storage`` or
  ``tracking_uri``) must lie in an existing folder: a mistyped path is a one-line error,
  never a new folder. Only the defaults under ``--root`` (the :class:`DefaultURL` values of
  :func:`default_storage` and :func:`default_tracking_uri`) create their folder.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import sqlite3
import tempfile
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from studies.errors import StudyError

CONNECT_TIMEOUT_S = 5.0
"""How long a server may take to answer before a command gives up with one line."""

_MASK = "***"


class DefaultURL(str):
    """A store URL that a command chose by default (under ``--root``), not one the user
    typed: opening it may create its folder. It stays a :class:`DefaultURL` through
    ``args.storage or spec.storage or default_storage(root)`` and pickling."""


def quiet_artifact_downloads() -> None:
    """Switch off MLflow's per-download progress bar (unless the environment sets it): the
    stores hold one small artifact per seed, and a bar each would flood stderr and break
    into the command's own bars. MLflow reads the variable at each download."""
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")


def default_storage(root: Path) -> DefaultURL:
    """The default Optuna storage: ``ROOT/optuna.db`` as an absolute SQLite URL."""
    return DefaultURL(f"sqlite:///{(root / 'optuna.db').resolve()}")


def default_tracking_uri(root: Path) -> DefaultURL:
    """The default MLflow store: ``ROOT/mlflow.db`` as an absolute SQLite URL."""
    return DefaultURL(f"sqlite:///{(root / 'mlflow.db').resolve()}")


def _local_parent(url: str) -> Path | None:
    """The folder a local store (SQLite file, journal file, ``file:`` folder) goes in."""
    if url.startswith("journal:"):
        return Path(url[len("journal:") :]).expanduser().parent
    sqlite = _sqlite_path(url)
    if sqlite is not None:
        return sqlite.parent
    if urlsplit(url).scheme == "file":
        return Path(urlsplit(url).path).parent
    return None


def _missing_folder(url: str, what: str) -> str | None:
    """``"WHAT URL: folder F does not exist"`` for a user's local store whose folder is
    missing; None when it exists, the URL is not local or it is a :class:`DefaultURL`."""
    parent = _local_parent(url)
    if parent is None or isinstance(url, DefaultURL) or parent.is_dir():
        return None
    return f"{what} {mask_url(url)}: folder {parent} does not exist"


def _make_parent(url: str, what: str, make_parents: bool) -> None:
    """Create the folder of a default (or ``make_parents``) local store; refuse a user's."""
    parent = _local_parent(url)
    if parent is None or parent.is_dir():
        return
    if not make_parents:
        problem = _missing_folder(url, what)
        if problem is not None:
            raise StudyError(problem)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"{what} {mask_url(url)}: {_first_line(exc)}") from None


def mask_url(url: str) -> str:
    """``url`` with any password replaced by ``***`` (user names and hosts are kept).

    Handles ``scheme://user:password@host/...`` URLs and ``password=...`` query or
    keyword arguments (libpq's ``postgresql://host/db?password=...``).
    """
    text = re.sub(r"(?i)(password=)[^&;\s]*", rf"\g<1>{_MASK}", url)
    try:
        parts = urlsplit(text)
    except ValueError:
        return text
    if parts.password is None:
        return text
    user = parts.username or ""
    host = parts.hostname or ""
    if ":" in host:  # IPv6 literal
        host = f"[{host}]"
    netloc = f"{user}:{_MASK}@{host}" + (f":{parts.port}" if parts.port else "")
    return urlunsplit((parts.scheme, netloc, parts.path, parts.query, parts.fragment))


def with_credentials(masked: str, credentials_from: str | None) -> str:
    """Put the password of ``credentials_from`` (a URL the user gave) into ``masked``.

    A stored URL is masked; to reopen it the user supplies their own URL (or only their
    password through ``LANDER_STORAGE_PASSWORD``). Never reads a password from a tag.
    """
    if _MASK not in masked:
        return masked
    password = None
    if credentials_from:
        password = urlsplit(credentials_from).password
    password = password or os.environ.get("LANDER_STORAGE_PASSWORD")
    if not password:
        raise StudyError(
            f"storage {masked} needs a password: pass --storage with the full URL "
            "or set LANDER_STORAGE_PASSWORD"
        )
    return masked.replace(_MASK, password, 1)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _sqlite_path(url: str) -> Path | None:
    if url.startswith("sqlite:///"):
        return Path(url[len("sqlite:///") :])
    return None


def _connect(host: str, port: int, what: str) -> socket.socket:
    """A TCP connection with a timeout, so that a dead server fails in seconds."""
    try:
        return socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise StudyError(f"{what} {host}:{port} cannot be reached: {reason}") from None


def probe_server(host: str, port: int, what: str) -> None:
    """A plain TCP connect with a timeout, so that a dead server fails in seconds."""
    _connect(host, port, what).close()


def _probe_url(url: str, what: str, default_port: int) -> None:
    parts = urlsplit(url)
    if parts.hostname:
        probe_server(parts.hostname, parts.port or default_port, f"{what} {mask_url(url)}:")


def _probe_health(uri: str) -> None:
    """GET the MLflow server's ``/health`` with a timeout: a server that accepts
    connections but does not answer (MLflow's client would retry for minutes) fails here."""
    import urllib.error
    import urllib.request

    shown = mask_url(uri)
    try:
        with urllib.request.urlopen(uri.rstrip("/") + "/health", timeout=CONNECT_TIMEOUT_S):
            pass
    except urllib.error.HTTPError as exc:
        raise StudyError(
            f"tracking server {shown} does not look like an MLflow server "
            f"(GET /health answered {exc.code})"
        ) from None
    except (TimeoutError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        if isinstance(reason, TimeoutError) or "timed out" in str(reason):
            raise StudyError(
                f"tracking server {shown} did not answer within {CONNECT_TIMEOUT_S:.0f} s"
            ) from None
        raise StudyError(f"tracking server {shown} cannot be used: {reason}") from None


_RDB_PORTS = {"postgresql": 5432, "mysql": 3306}


def open_storage(url: str, *, create: bool = True, make_parents: bool = False) -> Any:
    """An Optuna storage from a URL: any RDB URL, or ``journal:PATH`` for a journal file.

    Args:
        url: ``sqlite:////abs/path.db``, ``postgresql://...``, ``journal:PATH``, ...
        create: whether a missing SQLite or journal file may be created. Commands
            that only read pass ``False`` and get a one-line error instead.
        make_parents: whether a missing folder of the file may be created; without it
            only a :class:`DefaultURL` creates its folder (a user's URL must point into
            an existing folder).

    Raises:
        StudyError: the storage cannot be opened (the message masks any password).
    """
    import optuna
    from optuna.storages.journal import JournalFileBackend

    shown = mask_url(url)
    if url.startswith("journal:"):
        path = Path(url[len("journal:") :]).expanduser()
        if not create and not path.is_file():
            raise StudyError(f"storage {shown}: no such journal file")
        _make_parent(url, "storage", make_parents)
        try:
            return optuna.storages.JournalStorage(JournalFileBackend(str(path)))
        except Exception as exc:
            raise StudyError(f"storage {shown} cannot be opened: {_first_line(exc)}") from None
    sqlite = _sqlite_path(url)
    if sqlite is not None:
        if not create and not sqlite.is_file():
            raise StudyError(f"storage {shown}: no such database file")
        if create:
            _make_parent(url, "storage", make_parents)
        kwargs: dict[str, Any] = {"connect_args": {"timeout": 60}}
    else:
        scheme = urlsplit(url).scheme.split("+")[0]
        if scheme in _RDB_PORTS:
            _probe_url(url, "storage", _RDB_PORTS[scheme])
        kwargs = {"pool_pre_ping": True}
        if scheme == "postgresql":
            kwargs["connect_args"] = {"connect_timeout": int(CONNECT_TIMEOUT_S)}
    try:
        return optuna.storages.RDBStorage(url, engine_kwargs=kwargs)
    except Exception as exc:  # every backend raises its own types
        raise StudyError(f"storage {shown} cannot be opened: {_first_line(exc)}") from None


def open_tracking(uri: str, *, create: bool = True, make_parents: bool = False) -> Any:
    """An ``MlflowClient`` on ``uri``, checked with one cheap query.

    Args:
        uri: ``sqlite:////abs/path.db``, ``http(s)://host:port``, ``file:///...``, ...
        create: whether a missing SQLite store may be created (read-only commands pass
            ``False``).
        make_parents: whether a missing folder of the store may be created; without it
            only a :class:`DefaultURL` creates its folder.

    Raises:
        StudyError: the store cannot be used; a server that does not answer fails within
            ``CONNECT_TIMEOUT_S`` (MLflow's own retries would take minutes).
    """
    shown = mask_url(uri)
    scheme = urlsplit(uri).scheme
    allowed = ("sqlite", "http", "https", "file", "postgresql", "mysql", "databricks")
    if scheme.split("+")[0] not in allowed:
        raise StudyError(
            f"tracking URI {shown!r}: unknown scheme {scheme!r}; "
            "use sqlite:////ABS/PATH.db, http://HOST:PORT or file:///ABS/DIR"
        )
    sqlite = _sqlite_path(uri)
    if sqlite is not None and not create and not sqlite.is_file():
        raise StudyError(f"tracking URI {shown}: no such database file")
    if scheme == "file" and not create and not Path(urlsplit(uri).path).is_dir():
        raise StudyError(f"tracking URI {shown}: no such folder")
    if scheme in ("http", "https"):
        _probe_url(uri, "tracking server", 443 if scheme == "https" else 80)
        _probe_health(uri)
    if create and (sqlite is not None or scheme == "file"):
        _make_parent(uri, "tracking URI", make_parents)
    if create and sqlite is not None:
        seed_tracking_store(sqlite)
    from mlflow.tracking import MlflowClient

    try:
        client = MlflowClient(uri)
        client.search_experiments(max_results=1)
    except Exception as exc:
        raise StudyError(f"tracking URI {shown} cannot be used: {_first_line(exc)}") from None
    return client


def tracking_template() -> Path:
    """The empty, migrated SQLite tracking store that new ones start from: one per MLflow
    version, in the user's cache folder (``$XDG_CACHE_HOME``, else ``~/.cache``)."""
    import mlflow

    cache = Path(os.environ.get("XDG_CACHE_HOME") or "")
    if not cache.is_absolute():  # unset, or relative: the XDG rules ignore a relative one
        cache = Path.home() / ".cache"
    return cache / "lander" / f"mlflow-{mlflow.__version__}.db"


def seed_tracking_store(path: Path) -> None:
    """Start a new SQLite tracking store at ``path`` as a copy of :func:`tracking_template`.

    MLflow builds a new SQLite store by running its whole chain of schema migrations, 2-5 s
    each time. The template is the first store this MLflow version built here, less its
    default experiment; a copy is MLflow's schema byte for byte, and MLflow opens it as any
    store (its schema check, then its default experiment under the new store's artifact
    root). An existing ``path`` is left alone; a template that is not an empty, migrated
    store (a damaged file) is built again; where the cache cannot be written, MLflow builds
    the store itself.
    """
    if path.exists() or not path.parent.is_dir():
        return
    template = tracking_template()
    try:
        if template.is_file() and not _is_template(template):
            template.unlink()
        if not template.is_file():
            _build_tracking_template(template)
        part = path.with_name(f".{path.name}.{os.getpid()}.part")
        try:
            shutil.copyfile(template, part)
            os.link(part, path)  # fails if another process made the store meanwhile
        finally:
            part.unlink()
    except (OSError, ValueError, sqlite3.Error):
        return


def _is_template(path: Path) -> bool:
    """Whether ``path`` is an SQLite database of MLflow's schema without experiments."""
    try:
        connection = sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True)
        try:
            (version,) = connection.execute("SELECT version_num FROM alembic_version").fetchone()
            (experiments,) = connection.execute("SELECT count(*) FROM experiments").fetchone()
        finally:
            connection.close()
    except (sqlite3.Error, TypeError, ValueError):
        return False
    return bool(version) and experiments == 0


def _build_tracking_template(template: Path) -> None:
    from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore

    template.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=template.parent) as work:
        db = Path(work) / "mlflow.db"
        uri = f"sqlite:///{db}"
        SqlAlchemyStore(uri, (Path(work) / "artifacts").as_uri()).engine.dispose()
        connection = sqlite3.connect(db)
        try:
            with connection:  # MLflow makes it again in each new store, with that store's root
                connection.execute("DELETE FROM experiment_tags WHERE experiment_id = 0")
                connection.execute("DELETE FROM experiments WHERE experiment_id = 0")
        finally:
            connection.close()
        os.replace(db, template)


def experiment_id(client: Any, experiment: str, uri: str) -> str:
    """The id of ``experiment``; a ValueError listing the experiments if there is none."""
    found = client.get_experiment_by_name(experiment)
    if found is None:
        names = sorted(e.name for e in client.search_experiments())
        raise ValueError(
            f"--experiment {experiment!r} is not in {mask_url(uri)}; available: {names}"
        )
    return str(found.experiment_id)


# ------------------------------------------------- checks before a study starts

_STORAGE_SCHEMES: dict[str, int | None] = {"sqlite": None, **_RDB_PORTS}


def check_storage_url(url: str, what: str) -> None:
    """Reject an unknown scheme, a local file in a missing folder (unless ``url`` is a
    :class:`DefaultURL`) and a server that does not answer; creates nothing."""
    shown = mask_url(url)
    if url.startswith("journal:"):
        if not url[len("journal:") :].strip():
            raise ValueError(f"{what} {shown!r}: journal: needs a file, e.g. journal:runs/j.log")
        problem = _missing_folder(url, what)
        if problem is not None:
            raise ValueError(problem)
        return
    scheme = urlsplit(url).scheme.split("+")[0]
    if scheme not in _STORAGE_SCHEMES:
        raise ValueError(
            f"{what} {shown!r}: unknown scheme {scheme!r}; use sqlite:////ABS/PATH.db, "
            "postgresql://USER@HOST:PORT/DB, mysql://USER@HOST:PORT/DB or journal:PATH"
        )
    problem = _missing_folder(url, what)
    if problem is not None:
        raise ValueError(problem)
    default_port = _STORAGE_SCHEMES[scheme]
    host = urlsplit(url).hostname
    if default_port is not None and host:
        probe_server(host, urlsplit(url).port or default_port, f"{what} {shown}:")


def check_tracking_uri(uri: str, what: str) -> None:
    """Reject an unknown scheme, a local store in a missing folder (unless ``uri`` is a
    :class:`DefaultURL`) and a server that does not answer; creates nothing."""
    problem = _missing_folder(uri, what)
    if problem is not None:
        raise ValueError(problem)
    parts = urlsplit(uri)
    missing_sqlite = uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///") :]).exists()
    missing_folder = parts.scheme == "file" and not Path(parts.path).exists()
    if missing_sqlite or missing_folder:
        return  # a new local store: created when the sweep starts
    try:
        open_tracking(uri, create=False)
    except StudyError as exc:
        raise StudyError(f"{what}: {exc}") from None


#: HTTP/2's client connection preface and an empty SETTINGS frame. A Ray cluster's GCS
#: (and a Ray Client server, ``ray://``) speaks gRPC, over HTTP/2, and answers it with a
#: SETTINGS frame of its own.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_H2_SETTINGS = 4  # the frame type, the fourth byte of a frame's 9-byte header


TLS_VARIABLES = ("RAY_TLS_CA_CERT", "RAY_TLS_SERVER_CERT", "RAY_TLS_SERVER_KEY")
"""The files Ray's TLS reads (``RAY_USE_TLS=1``): the CA, and this side's certificate and
key (Ray presents the same pair from every process of a cluster)."""


def ray_uses_tls() -> bool:
    """Whether Ray talks TLS here, as Ray itself reads ``RAY_USE_TLS``."""
    return os.environ.get("RAY_USE_TLS", "0").strip().lower() in ("1", "true")


def _probe_tls(host: str, port: int, what: str) -> None:
    """The TLS handshake and HTTP/2 start of a gRPC channel, as Ray's client makes them:
    grpcio's own readiness check, with Ray's certificates."""
    import grpc

    files: dict[str, bytes | None] = {}
    for name in TLS_VARIABLES:
        path = os.environ.get(name)
        try:
            files[name] = Path(path).read_bytes() if path else None
        except OSError as exc:
            raise StudyError(f"{name} {path!r}: {exc.strerror or exc}") from None
    credentials = grpc.ssl_channel_credentials(
        root_certificates=files["RAY_TLS_CA_CERT"],
        private_key=files["RAY_TLS_SERVER_KEY"],
        certificate_chain=files["RAY_TLS_SERVER_CERT"],
    )
    channel = grpc.secure_channel(f"{host}:{port}", credentials)
    try:
        grpc.channel_ready_future(channel).result(timeout=CONNECT_TIMEOUT_S)
    except grpc.FutureTimeoutError:
        raise StudyError(
            f"{what} {host}:{port} does not complete a TLS handshake as a Ray head with "
            f"RAY_USE_TLS=1 does (within {CONNECT_TIMEOUT_S:g} s); allowed: the address of "
            "a Ray cluster's head started with TLS, and RAY_TLS_CA_CERT naming the CA that "
            "signed its certificate (or RAY_USE_TLS=0 for a cluster without TLS)"
        ) from None
    finally:
        channel.close()


def probe_grpc(host: str, port: int, what: str) -> None:
    """Connect to ``host:port`` and check that it answers as a gRPC server does.

    ``ray.init`` pointed at a port that accepts connections but is no Ray cluster (the
    dashboard's HTTP port 8265 is the likely mistake) retries for minutes; this fails in
    seconds, naming the port. With ``RAY_USE_TLS=1`` the check is grpcio's channel
    readiness over TLS with Ray's certificates (:func:`_probe_tls`).
    """
    if ray_uses_tls():
        probe_server(host, port, what)  # unreachable: the same one line as without TLS
        _probe_tls(host, port, what)
        return
    head, silent = b"", False
    with _connect(host, port, what) as sock:
        try:
            sock.sendall(_H2_PREFACE)
            while len(head) < 9 and (chunk := sock.recv(9 - len(head))):
                head += chunk
        except TimeoutError:
            silent = True
        except OSError:  # reset: whatever it is, it is not a gRPC server
            pass
    if silent or len(head) < 9 or head[3] != _H2_SETTINGS:
        answer = "does not answer" if silent else "answers, but not as Ray does (gRPC)"
        raise StudyError(
            f"{what} {host}:{port} {answer}; allowed: the address of a Ray cluster's head "
            "(`ray start --head` prints it; port 6379 unless --port said otherwise), not "
            "its dashboard's"
        )


def ray_host_port(address: str) -> tuple[str, int] | None:
    """The host and port of a ``HOST:PORT`` or ``SCHEME://HOST:PORT`` Ray address (None:
    another form, such as ``auto``)."""
    host, _, port = address.split("://", 1)[-1].rpartition(":")
    return (host, int(port)) if host and port.isdigit() else None


def check_ray_address(address: str | None) -> None:
    """Probe a ``HOST:PORT`` Ray address before anything starts (seconds, not minutes):
    it must be reachable and answer as a Ray cluster does (:func:`probe_grpc`)."""
    if address in (None, "", "local", "auto"):
        return
    assert address is not None
    named = "RAY_ADDRESS" if address == os.environ.get("RAY_ADDRESS") else "--ray-address"
    where = ray_host_port(address)
    if where is None:
        raise ValueError(f"{named} {address!r}: expected HOST:PORT, ray://HOST:PORT, auto or local")
    probe_grpc(*where, named)


__all__ = [
    "CONNECT_TIMEOUT_S",
    "DefaultURL",
    "check_ray_address",
    "check_storage_url",
    "check_tracking_uri",
    "default_storage",
    "default_tracking_uri",
    "experiment_id",
    "mask_url",
    "open_storage",
    "open_tracking",
    "probe_grpc",
    "probe_server",
    "ray_host_port",
    "ray_uses_tls",
    "with_credentials",
]
