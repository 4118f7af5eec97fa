"""Python client of mtc-server's client API: the wire contract of `mtc` (client/main.cc).

    from mtc.client import Client
    with Client() as c:              # $MTC_SERVER, else $MTC_HOME/server.json, else :7700
        job = c.submit_eval({"methods": ["notl", "tl"], "scenarios": {"split": "test"},
                             "penetrations": [1.0], "repeats": 1, "horizonSteps": 300})
        final = c.watch(job, callback=print)
        table = c.results(job)                       # Table III rows (pandas)
        episodes = c.results(job, per_scenario=True)  # one row per episode

Wire (common/transport.h, RequestClient): one DEALER socket per Client, connected to the
server's ROUTER. A request is two frames, [b"", Envelope] (mtc/v1/common.proto: version 1, a
request_id counting from 1, sender_id "mtc-py", the payload's full type name and bytes); the
reply is [b"", Envelope] with the same request_id carrying the reply message or an Error
(code and a message naming the field). Replies to earlier requests, and frames that are not an
Envelope of version 1, are dropped. After a timeout the socket is closed and a new one
connected, so that a late reply can not be taken for the answer to the next request; a
handshake the server refuses (CURVE key not on its allow-list, CURVE required) fails at once.

Errors: RequestRefused (an Error reply: invalid spec, unknown job, ...), ServerUnavailable (no
reply within timeout_s, a refused handshake, or an UNAVAILABLE reply: retry later), ValueError
for bad arguments (naming the argument or spec field), ProtocolError for a reply that is not
what the request asks for.

Threading: calls of one Client are serialized by a lock (its socket is used by one thread at
a time); a Client is not usable after fork(). Needs pyzmq and protobuf; pandas only for
results() and events().
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import stat
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, List, Mapping, Optional, Tuple, Union

import zmq
from google.protobuf import json_format
from google.protobuf.message import DecodeError, Message
from zmq.utils import z85
from zmq.utils.monitor import recv_monitor_message

from mtc.v1 import common_pb2, eval_pb2, jobs_pb2

if TYPE_CHECKING:
    import pandas

__all__ = [
    "Client", "Job", "Event", "RequestRefused", "ServerUnavailable", "ProtocolError",
    "default_server", "ARTIFACTS", "TERMINAL_STATES",
]

DEFAULT_SERVER = "tcp://127.0.0.1:7700"
ARTIFACTS = ("policy", "best", "checkpoint", "metrics", "report")  # what download() names; the server decides
TERMINAL_STATES = frozenset({"succeeded", "failed", "cancelled"})
_PROTOCOL_VERSION = common_pb2.PROTOCOL_VERSION_CURRENT
_SENDER_ID = "mtc-py"
_EVENT_PAGE = 200           # events per WatchJob reply at most (server/client_api.cc)
_MAX_FRAME_BYTES = 64 << 20  # transport::kMaxFrameBytes
_HWM = 100                   # RequestClient's high-water marks
_Z85 = set("0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#")
_CURVE_HINT = "if the server requires CURVE keys, check curve_secret and curve_server_key"
_HANDSHAKE_EVENTS = (zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                     | zmq.EVENT_HANDSHAKE_FAILED_AUTH)
_SpecArg = Union[Mapping[str, Any], Message, str, "os.PathLike[str]"]


class RequestRefused(RuntimeError):
    """The server refused the request. `code` is its ErrorCode without the prefix
    ("INVALID_ARGUMENT", "NOT_FOUND", "UNKNOWN_TYPE", ...), `message` says what was wrong."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code, self.message = code, message


class ServerUnavailable(ConnectionError):
    """No reply from `endpoint`: nothing answered within the timeout, the server refused the
    handshake (CURVE), or it replied UNAVAILABLE/TIMEOUT (`code` is then set; it is up but takes
    no jobs now). Retrying later may succeed."""

    def __init__(self, endpoint: str, message: str, code: Optional[str] = None):
        super().__init__(message)
        self.endpoint, self.code = endpoint, code


class ProtocolError(RuntimeError):
    """The server's reply is not the message the request asks for (a server of another build)."""


def _enum_label(enum: Any, value: int) -> str:
    """ "JOB_STATE_RUNNING" -> "running", "TOPOLOGY_CATEGORY_ROUNDABOUT" -> "roundabout"."""
    v = enum.values_by_number.get(value)
    if v is None:
        return f"unknown({value})"
    prefix = re.sub(r"(?<!^)(?=[A-Z])", "_", enum.name).upper() + "_"
    return v.name[len(prefix):].lower() if v.name.startswith(prefix) else v.name.lower()


def _row(msg: Message) -> dict:
    """Every scalar field of `msg` by its proto name, enums as labels (DataFrame rows)."""
    out = {}
    for f in msg.DESCRIPTOR.fields:
        value = getattr(msg, f.name)
        out[f.name] = _enum_label(f.enum_type, value) if f.enum_type is not None else value
    return out


def _frame(messages: List[Message], cls: Any) -> "pandas.DataFrame":
    import pandas  # only results() and events() need it

    columns = [f.name for f in cls.DESCRIPTOR.fields]
    return pandas.DataFrame([_row(m) for m in messages], columns=columns)


@dataclasses.dataclass(frozen=True)
class Job:
    """One job as the server reports it (mtc.v1.JobStatus)."""

    job_id: str
    kind: str              # "train" or "eval"
    state: str             # queued, running, succeeded, failed, cancelled
    name: str
    progress: float        # 0..1
    reason: str            # why it failed or was cancelled
    created_unix_ms: int
    started_unix_ms: int
    finished_unix_ms: int
    spec: dict             # its TrainSpec / EvalSpec, proto field names
    proto: jobs_pb2.JobStatus = dataclasses.field(repr=False, compare=False)

    @property
    def done(self) -> bool:
        return self.state in TERMINAL_STATES

    @classmethod
    def from_proto(cls, p: jobs_pb2.JobStatus) -> "Job":
        spec = p.train if p.HasField("train") else p.eval
        return cls(p.job_id, p.kind, _enum_label(jobs_pb2.JobState.DESCRIPTOR, p.state), p.name,
                   p.progress, p.reason, p.created_unix_ms, p.started_unix_ms, p.finished_unix_ms,
                   json_format.MessageToDict(spec, preserving_proto_field_name=True), p)


@dataclasses.dataclass(frozen=True)
class Event:
    """One progress event of a job (mtc.v1.JobEvent); `seq` increases per job."""

    job_id: str
    seq: int
    unix_ms: int
    state: str
    message: str
    progress: float
    updates: int
    env_steps: int
    episode_return: float
    collisions: int
    updates_per_s: float
    eta_s: float

    @classmethod
    def from_proto(cls, e: jobs_pb2.JobEvent) -> "Event":
        return cls(e.job_id, e.seq, e.unix_ms, _enum_label(jobs_pb2.JobState.DESCRIPTOR, e.state),
                   e.message, e.progress, e.updates, e.env_steps, e.episode_return,
                   e.collisions, e.updates_per_s, e.eta_s)

    def __str__(self) -> str:
        eta = f"  eta {int(self.eta_s)} s" if self.eta_s > 0 else ""
        pct = int(self.progress * 100)
        return f"[{self.job_id} {self.state} {pct}%] {self.message}{eta}"


# ------------------------------------------------------------------ configuration


def _mtc_home() -> Path:
    return Path(os.environ.get("MTC_HOME") or "./mtc-data")


def _server_json() -> dict:
    """$MTC_HOME/server.json, written by a running mtc-server ({} when absent or unreadable)."""
    try:
        data = json.loads((_mtc_home() / "server.json").read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def default_server() -> str:
    """The endpoint `mtc` uses: $MTC_SERVER, else the "client" endpoint of
    $MTC_HOME/server.json (MTC_HOME defaults to ./mtc-data), else tcp://127.0.0.1:7700."""
    endpoint = os.environ.get("MTC_SERVER") or _server_json().get("client")
    return endpoint if isinstance(endpoint, str) and endpoint else DEFAULT_SERVER


def _is_key(text: str) -> bool:
    """40 Z85 characters that decode (common/security.cc ValidateCurveKey)."""
    if len(text) != 40 or not set(text) <= _Z85:
        return False
    try:
        z85.decode(text)
    except Exception:  # a 5-character group above 2^32 does not decode
        return False
    return True


def _first_key_token(text: str, what: str) -> str:
    """The first token of the first line that is not blank or a comment ('#' is a Z85 character:
    a line starting with one is a comment unless it starts with a whole key)."""
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        token = line.split()[0] if line else ""
        if not line or (line.startswith("#") and not _is_key(token)):
            continue
        if not _is_key(token):
            raise ValueError(f"{what}:{n}: a CURVE key is 40 Z85 characters, got {token[:48]!r}")
        return token
    raise ValueError(f"{what} holds no key")


def _read_secret_key(path: Union[str, "os.PathLike[str]"]) -> Tuple[str, str]:
    """(public, secret) Z85 keys from a BASE.key written by `mtc keygen`."""
    what = f"curve_secret: secret key file {os.fspath(path)}"
    try:
        mode = os.stat(path).st_mode
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{what}: {e}") from None
    if mode & 0o077:
        warnings.warn(f"{what} is readable by group or others (mode {stat.S_IMODE(mode):o}); "
                      "chmod 600 it", stacklevel=3)
    secret = _first_key_token(text, what)
    return zmq.curve_public(secret.encode()).decode(), secret


def _read_public_key(text_or_path: Union[str, "os.PathLike[str]"]) -> str:
    """A public key given as 40 Z85 characters or as a file (NAME.pub) starting with one."""
    if isinstance(text_or_path, str) and _is_key(text_or_path):
        return text_or_path
    try:
        text = Path(text_or_path).read_text()
    except (OSError, UnicodeDecodeError, TypeError):
        raise ValueError(f"curve_server_key: {text_or_path!r} is neither a 40-character Z85 "
                         "public key nor a readable file") from None
    return _first_key_token(text, f"curve_server_key: public key file {os.fspath(text_or_path)}")


def _positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number of seconds, got {value!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


def _job_id(job_id: Any) -> str:
    if not isinstance(job_id, str) or not job_id:
        raise ValueError(f"job_id must be a non-empty string, got {job_id!r}")
    return job_id


def _spec_message(spec: _SpecArg, cls: Any) -> Message:
    """A TrainSpec / EvalSpec from a message, a dict (protobuf JSON names or proto names) or the
    path of a JSON file (`mtc submit --spec FILE.json`). ValueError names the field."""
    name = cls.DESCRIPTOR.full_name
    if isinstance(spec, cls):
        return spec
    if isinstance(spec, Message):
        raise ValueError(f"spec: expected a {name}, got a {spec.DESCRIPTOR.full_name}")
    where = "spec"
    if isinstance(spec, (str, os.PathLike)):
        where = f"spec {os.fspath(spec)}"
        try:
            spec = json.loads(Path(spec).read_text())
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"{where}: {e}") from None
        except ValueError as e:
            raise ValueError(f"{where}: not JSON: {e}") from None
    if not isinstance(spec, Mapping):
        raise ValueError(f"{where}: expected a dict, a {name} or a JSON file, got "
                         f"{type(spec).__name__}")
    try:
        return json_format.ParseDict(dict(spec), cls())
    except json_format.ParseError as e:
        raise ValueError(f"{where}: {e}") from None


def _write_atomic(path: Path, data: bytes) -> None:
    """Writes `data` to `path` through a temporary file in its directory and a rename: `path`
    holds either its old content or all of `data` (common/file_util.h WriteFileAtomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 is for secrets; an artifact is not one
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


# ------------------------------------------------------------------ the client


class Client:
    """A connection to mtc-server's client API.

    server: endpoint (default_server()). curve_secret: this client's BASE.key from
    `mtc keygen` ($MTC_CURVE_SECRET). curve_server_key: the server's public key, 40 Z85
    characters or its .pub file ($MTC_CURVE_SERVER_KEY; with curve_secret, default from
    $MTC_HOME/server.json). Both or neither: CURVE is on exactly when both are known.
    timeout_s: how long one request waits for its reply (results and download: 3x, one
    watch poll: at most 5 s), then ServerUnavailable. Connecting does not wait for the server.
    """

    def __init__(self, server: Optional[str] = None,
                 curve_secret: Union[str, "os.PathLike[str]", None] = None,
                 curve_server_key: Union[str, "os.PathLike[str]", None] = None,
                 timeout_s: float = 10.0):
        self.server = default_server() if server is None else server
        if not isinstance(self.server, str) or not self.server:
            raise ValueError(f"server must be an endpoint such as {DEFAULT_SERVER}, "
                             f"got {self.server!r}")
        self.timeout_s = _positive("timeout_s", timeout_s)
        secret = curve_secret if curve_secret is not None else os.environ.get("MTC_CURVE_SECRET")
        server_key = (curve_server_key if curve_server_key is not None
                      else os.environ.get("MTC_CURVE_SERVER_KEY"))
        if (secret or server_key) and not zmq.has("curve"):
            raise ValueError("curve_secret/curve_server_key: this libzmq "
                             f"{zmq.zmq_version()} was built without CURVE")
        self._keys = _read_secret_key(secret) if secret else None
        if not server_key and self._keys:
            server_key = _server_json().get("curve_server_key") or None
        self._server_key = _read_public_key(server_key) if server_key else None
        if self._keys and not self._server_key:
            raise ValueError("curve_server_key is needed with curve_secret: the server's public "
                             "key (40 Z85 characters or its .pub file)")
        if self._server_key and not self._keys:
            raise ValueError("curve_secret is needed with curve_server_key: this client's own key "
                             "pair, the BASE.key written by `mtc keygen`")
        self._lock = threading.Lock()
        self._ctx = zmq.Context()
        self._socket: Optional[zmq.Socket] = None
        self._monitor: Optional[zmq.Socket] = None
        self._handshake_why = ""
        self._next_id = 0
        try:
            self._connect()
        except zmq.ZMQError as e:
            self.close()
            raise ValueError(f"server: cannot connect {self.server!r}: {e}") from None

    def __repr__(self) -> str:
        return f"Client({self.server!r}, curve={'on' if self._keys else 'off'})"

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Closes the socket and the context; later calls raise ValueError."""
        with self._lock:
            self._disconnect()
            if not self._ctx.closed:
                self._ctx.destroy(linger=0)

    # ---------------------------------------------------------------- requests

    def submit_train(self, spec: _SpecArg) -> str:
        """Submits a training job (a TrainSpec: message, dict or JSON file); returns its id."""
        return self._submit("train", _spec_message(spec, jobs_pb2.TrainSpec))

    def submit_eval(self, spec: _SpecArg) -> str:
        """Submits an evaluation job (an EvalSpec: message, dict or JSON file); returns its id."""
        return self._submit("eval", _spec_message(spec, jobs_pb2.EvalSpec))

    def jobs(self, limit: int = 50) -> List[Job]:
        """The newest `limit` jobs (0: all), newest first."""
        if not isinstance(limit, int) or not 0 <= limit < 2**32:
            raise ValueError(f"limit must be an integer in [0, 2^32), got {limit!r}")
        reply = self._call(jobs_pb2.ListJobs(limit=limit), jobs_pb2.ListJobsReply)
        return [Job.from_proto(j) for j in reply.jobs]

    def job(self, job_id: str) -> Job:
        """One job's status; RequestRefused NOT_FOUND for an unknown id."""
        return Job.from_proto(self._call(jobs_pb2.GetJob(job_id=_job_id(job_id)),
                                         jobs_pb2.JobStatus))

    status = job

    def cancel(self, job_id: str) -> Job:
        """Cancels a queued or running job (a finished one is left as it is); its status after."""
        return Job.from_proto(self._call(jobs_pb2.CancelJob(job_id=_job_id(job_id)),
                                         jobs_pb2.JobStatus))

    def watch(self, job_id: str, callback: Optional[Callable[[Event], Any]] = None,
              poll_s: float = 0.5, timeout_s: Optional[float] = None) -> Job:
        """Follows a job until it ends: calls `callback` with each new Event, oldest first, and
        returns the final Job (check .state). Like `mtc watch`, up to 12 polls in a row without
        a reply (a restarting server) are retried 1 s apart before ServerUnavailable is raised.
        timeout_s: give up after that long with TimeoutError (None: wait for the end)."""
        _job_id(job_id)
        poll_s = _positive("poll_s", poll_s)
        deadline = None if timeout_s is None else time.monotonic() + _positive("timeout_s",
                                                                                timeout_s)
        after, misses = 0, 0
        while True:
            try:
                reply = self._call(jobs_pb2.WatchJob(job_id=job_id, after_seq=after),
                                   jobs_pb2.WatchJobReply, min(self.timeout_s, 5.0))
            except ServerUnavailable:
                misses += 1
                if misses >= 12:
                    raise
                self._sleep_until(1.0, deadline, job_id)
                continue
            misses = 0
            for e in reply.events:
                after = e.seq
                if callback is not None:
                    callback(Event.from_proto(e))
            if len(reply.events) >= _EVENT_PAGE:
                continue  # more events are waiting: read them before sleeping or returning
            job = Job.from_proto(reply.status)
            if job.done:
                return job
            self._sleep_until(poll_s, deadline, job_id)

    def events(self, job_id: str) -> "pandas.DataFrame":
        """All events of a job so far, oldest first: one row per JobEvent (seq, unix_ms, state,
        message, updates, env_steps, episode_return, collisions, updates_per_s, eta_s,
        progress; `mtc events`, for learning curves)."""
        _job_id(job_id)
        events: List[jobs_pb2.JobEvent] = []
        while True:
            after = events[-1].seq if events else 0
            reply = self._call(jobs_pb2.WatchJob(job_id=job_id, after_seq=after),
                               jobs_pb2.WatchJobReply)
            if not reply.events:
                break
            events.extend(reply.events)
        df = _frame(events, jobs_pb2.JobEvent)
        return df.drop(columns=["job_id"])

    def report(self, job_id: str) -> eval_pb2.EvalReport:
        """The evaluation report of an eval job (or of a train job with periodic evaluation)."""
        reply = self._call(jobs_pb2.GetResults(job_id=_job_id(job_id)),
                           jobs_pb2.GetResultsReply, 3 * self.timeout_s)
        return reply.report

    def results(self, job_id: str, per_scenario: bool = False) -> "pandas.DataFrame":
        """The results of an eval job as a DataFrame (so far, while it runs).

        Default: the paper's Table III, one row per EvalRow (method, penetration, subset in
        all/intersection/roundabout, throughput_rate_e3, avg_wait_s, collisions_per_1000,
        episodes) in the server's order, as `mtc results --format csv`. per_scenario=True: one
        row per episode (EpisodeMetrics: scenario_id, category, method, penetration, seed,
        steps, avg_wait_s, throughput_rate, ..., failed, error), sorted by scenario, method,
        penetration and seed, as the per-scenario table of `mtc results --per-scenario`.
        A train job's rows are its periodic evaluations ("policy@<updates>")."""
        report = self.report(job_id)
        if not per_scenario:
            return _frame(list(report.rows), eval_pb2.EvalRow)
        episodes = sorted(report.episodes,
                          key=lambda e: (e.scenario_id, e.method, e.penetration, e.seed))
        return _frame(episodes, eval_pb2.EpisodeMetrics).reset_index(drop=True)

    def download(self, job_id: str, name: str,
                 out: Union[str, "os.PathLike[str]", None] = None) -> Path:
        """Fetches artifact `name` of a job (policy, best, checkpoint, metrics, report; see ARTIFACTS)
        in chunks of at most 1 MiB and writes it atomically to `out` (a file, or a directory
        for the default name), default ./<job_id>-<name>.pb (.md for report); returns the path.
        RequestRefused NOT_FOUND when the job has no such artifact (yet)."""
        _job_id(job_id)
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be an artifact name such as {', '.join(ARTIFACTS)}, "
                             f"got {name!r}")
        data = bytearray()
        while True:
            reply = self._call(
                jobs_pb2.DownloadArtifact(job_id=job_id, name=name, offset=len(data)),
                jobs_pb2.DownloadArtifactReply, 3 * self.timeout_s)
            data += reply.data
            if reply.last or len(data) >= reply.total_size:
                break
            if not reply.data:
                raise ProtocolError(f"download of {name} of {job_id} stalled at {len(data)} of "
                                    f"{reply.total_size} bytes")
        ext = {"report": ".md", "metrics": ".csv"}.get(name, ".pb")
        default = f"{job_id}-{name}{ext}"
        path = Path(default) if out is None else Path(out)
        if path.is_dir() or str(out).endswith(("/", os.sep)):
            path = path / default
        _write_atomic(path, bytes(data))
        return path

    # ---------------------------------------------------------------- transport

    def _submit(self, kind: str, spec: Message) -> str:
        submit = jobs_pb2.SubmitJob()
        getattr(submit, kind).CopyFrom(spec)
        getattr(submit, kind).SetInParent()  # an empty spec still names its kind
        return self._call(submit, jobs_pb2.SubmitJobReply).job_id

    @staticmethod
    def _sleep_until(seconds: float, deadline: Optional[float], job_id: str) -> None:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"watch {job_id}: the job did not end within timeout_s")
            seconds = min(seconds, left)
        time.sleep(seconds)

    def _connect(self) -> None:
        sock = self._ctx.socket(zmq.DEALER)
        self._socket = sock
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.SNDHWM, _HWM)
        sock.setsockopt(zmq.RCVHWM, _HWM)
        sock.setsockopt(zmq.MAXMSGSIZE, _MAX_FRAME_BYTES)
        if self._keys:
            sock.setsockopt(zmq.CURVE_SERVERKEY, self._server_key.encode())
            sock.setsockopt(zmq.CURVE_PUBLICKEY, self._keys[0].encode())
            sock.setsockopt(zmq.CURVE_SECRETKEY, self._keys[1].encode())
        # A DEALER just waits when a handshake fails: the monitor tells why.
        self._handshake_why = ""
        try:
            self._monitor = sock.get_monitor_socket(_HANDSHAKE_EVENTS)
        except zmq.ZMQError:
            self._monitor = None
        sock.connect(self.server)

    def _disconnect(self) -> None:
        if self._socket is not None:
            if self._monitor is not None:
                try:
                    self._socket.disable_monitor()
                except zmq.ZMQError:
                    pass
                self._monitor.close(linger=0)
            self._socket.close(linger=0)
        self._socket = self._monitor = None

    def _reset(self) -> None:
        """A new socket, so that a late reply can not answer the next request."""
        self._disconnect()
        self._connect()

    def _drain_monitor(self) -> bool:
        """Reads the monitor's handshake failures into _handshake_why; True when the server
        refused the handshake for good (key not allowed, CURVE required)."""
        definitive = False
        while self._monitor is not None and self._monitor.poll(0):
            try:
                msg = recv_monitor_message(self._monitor, zmq.NOBLOCK)
            except (zmq.ZMQError, ValueError):
                break
            event, value = msg["event"], msg["value"]
            if event == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
                self._handshake_why = (
                    f"the server refused this client's CURVE key (ZAP status {value}): public "
                    f"key {self._keys[0] if self._keys else '-'} is not on its allow-list; ask "
                    "its operator to add it")
                definitive = True
            elif (event == zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                  and value == zmq.PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH):
                self._handshake_why = (
                    "the server does not use CURVE but this client was given curve_server_key"
                    if self._keys else
                    "the server requires CURVE and this client has no keys: give curve_secret "
                    "(a BASE.key from `mtc keygen`) and curve_server_key")
                definitive = True
            elif (event == zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                  and value == zmq.PROTOCOL_ERROR_ZMTP_CRYPTOGRAPHIC):
                self._handshake_why = ("the CURVE handshake failed cryptographically: is "
                                       "curve_server_key the server's public key?")
            elif event == zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL and self._keys:
                self._handshake_why = (f"the server dropped the CURVE handshake: is "
                                       f"curve_server_key ({self._server_key}) the server's "
                                       "public key?")
            else:
                self._handshake_why = (f"the handshake with the server failed (event {event}, "
                                       f"code {value}); {_CURVE_HINT}")
        return definitive

    def _call(self, request: Message, reply_cls: Any, timeout_s: Optional[float] = None):
        """Sends `request`, waits up to timeout_s for the Envelope answering it, returns the
        unpacked reply_cls message. Raises RequestRefused / ServerUnavailable / ProtocolError."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        with self._lock:
            if self._socket is None:
                raise ValueError("this Client is closed")
            self._next_id += 1
            request_id = self._next_id
            frame = common_pb2.Envelope(
                version=_PROTOCOL_VERSION, request_id=request_id, sender_id=_SENDER_ID,
                payload_type=request.DESCRIPTOR.full_name, payload=request.SerializeToString(),
                sent_unix_ms=int(time.time() * 1000)).SerializeToString()
            try:
                self._socket.send_multipart([b"", frame], flags=zmq.NOBLOCK)
            except zmq.Again:
                self._reset()
                raise ServerUnavailable(self.server, f"cannot send to {self.server}: no "
                                        "connected peer, or its queue is full") from None
            deadline = time.monotonic() + timeout_s
            rejected = ""
            poller = zmq.Poller()
            poller.register(self._socket, zmq.POLLIN)
            if self._monitor is not None:
                poller.register(self._monitor, zmq.POLLIN)
            while True:
                left_ms = max(0, int((deadline - time.monotonic()) * 1000))
                ready = dict(poller.poll(left_ms))
                if self._monitor in ready and self._drain_monitor():
                    why = self._handshake_why
                    self._reset()
                    raise ServerUnavailable(self.server, f"no reply from {self.server}: {why}")
                if self._socket not in ready:
                    if time.monotonic() < deadline:
                        continue
                    self._drain_monitor()
                    why = self._handshake_why or rejected
                    self._reset()
                    raise ServerUnavailable(
                        self.server, f"no reply from {self.server} within "
                        f"{int(timeout_s * 1000)} ms" + (f": {why}" if why else f"; {_CURVE_HINT}"))
                env = common_pb2.Envelope()
                try:
                    env.ParseFromString(self._socket.recv_multipart(zmq.NOBLOCK)[-1])
                except (zmq.Again, DecodeError):
                    continue
                if not env.HasField("error") and not env.payload_type:
                    continue  # neither a reply nor an error: not an mtc envelope
                if env.version != _PROTOCOL_VERSION:
                    rejected = (f"the server speaks protocol version {env.version}, this client "
                                f"v{_PROTOCOL_VERSION}")
                    continue
                if env.request_id != request_id:
                    continue  # a stale reply to an earlier request
                if env.HasField("error"):
                    raise self._refusal(env.error)
                if env.payload_type != reply_cls.DESCRIPTOR.full_name:
                    raise ProtocolError(f"{request.DESCRIPTOR.full_name}: expected a "
                                        f"{reply_cls.DESCRIPTOR.full_name} from {self.server}, "
                                        f"got {env.payload_type!r}")
                reply = reply_cls()
                try:
                    reply.ParseFromString(env.payload)
                except DecodeError:
                    raise ProtocolError(f"payload of {env.payload_type} ({len(env.payload)} "
                                        "bytes) does not parse") from None
                return reply

    def _refusal(self, error: common_pb2.Error) -> Exception:
        code = _enum_label(common_pb2.ErrorCode.DESCRIPTOR, error.code).upper()
        if error.code in (common_pb2.ERROR_CODE_UNAVAILABLE, common_pb2.ERROR_CODE_TIMEOUT):
            return ServerUnavailable(self.server, f"{code}: {error.message}", code)
        return RequestRefused(code, error.message)
