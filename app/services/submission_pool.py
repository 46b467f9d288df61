"""The API's submission processes: ``app.services.submissions.submit`` run beside the event loop.

A submission is CPU-bound Python (validation and the canonical form: ~8 ms for a JSON case, ~250 ms
for a workbook) and a database write of two copies of its input (~450 kB each for a JSON case). In the
API process it would hold its one interpreter lock: every other request waits, and one core is used
however many there are. A ``SubmissionPool`` keeps ``processes`` processes, forked by the service
process's fork server (``app.process.forkserver``, which imported the input layer once), each with its own
database engine and its own pipe: a request takes an idle process, sends it the input and the caller,
and waits (the lock released) for the accepted submission, or for the refusal ``submit`` raises
(``InputErrors``, ``Forbidden``, ``RateLimited``, a database ``OperationalError``), which is raised here
as ``submit`` would. Only that short answer comes back: the input and its canonical form go from the
process to the database. One pipe per process and no helper threads:
``concurrent.futures.ProcessPoolExecutor`` passes each call through two queues and two helper threads,
measured at 4 ms more per call than this on a 450 kB case.

Inputs are validated at most ``validating_at_once`` at a time (one per core), but there are more
processes than that. A process says when its input is judged, before it writes to the database, and
hands its validation slot on: the next input is validated while this one waits for the write lock and
the sync of its commit (p50 8, p99 20-30 ms at 15 submissions/s), instead of waiting for it. With four
processes and two slots on two cores, the p99 of the wait for a process fell from 26 to 17 ms (the mean
of ten runs each, alternated, 50 clients at 15/s); more processes validating at once only share the cores.

The submission's id is chosen here, before the input is sent, so that a process lost with an input
(killed, out of memory, or stopped at the time limit) can be asked after: the database says whether it
stored that submission (then it is accepted, exactly once) or not. If not, a process that died is
replaced and the input tried once more on the new one; if that dies too the input is not judged
(``SubmissionUnavailable``: 503, try again). An input that takes longer than the time limit is refused
(``InputErrors``, rule ``validation_time_limit``: 422) and its process is killed and replaced. A
process exits when the API process closes its pipe, or dies with it.
"""

from __future__ import annotations

import logging
import pickle
import queue
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection

from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.models import new_id
from app.inputs.errors import InputError, InputErrors
from app.process.forkserver import fork_server_context
from app.process.memory import freeze_loaded_objects
from app.security import Forbidden, Principal, RateLimited
from app.services.submissions import AcceptedSubmission, Mode, stored_submission, submit

log = logging.getLogger("co2ta.submissions")
_READY = b"ready"
_VALIDATED = b"validated"  # sent before the outcome, once the input is judged
# what ``submit`` raises for a refused input: raised in the API process as it is
_REFUSALS = (InputErrors, Forbidden, RateLimited)


class SubmissionUnavailable(RuntimeError):
    """The submission process died over the input twice (on two processes): try again later."""


class SubmissionFailed(RuntimeError):
    """``submit`` raised something unexpected in a submission process: a bug, answered as any unexpected
    error (500 with an error id); the process's traceback is the message."""


@dataclass(frozen=True)
class _Crash:
    traceback: str


class _SubmissionProcess:
    """One submission process and the API's end of its pipe; it serves once ``wait_ready`` returns."""

    def __init__(self, context, settings: Settings):
        self.connection, child_end = context.Pipe()
        self.process = context.Process(
            target=_serve, args=(child_end, settings), name="co2ta-submissions", daemon=True
        )
        self.process.start()
        child_end.close()  # the child's copy is its own: a dead child then reads as EOF here

    def wait_ready(self) -> None:
        if self.connection.recv_bytes() != _READY:
            raise RuntimeError("a submission process did not start")

    def submit(
        self, arguments: tuple, time_limit_seconds: float, on_validated: Callable[[], None]
    ) -> AcceptedSubmission | Exception | _Crash:
        """The outcome, or ``TimeoutError`` when there is none within ``time_limit_seconds``;
        ``on_validated`` is called when the process says the input is judged."""
        deadline = time.monotonic() + time_limit_seconds
        self.connection.send_bytes(pickle.dumps(arguments, protocol=pickle.HIGHEST_PROTOCOL))
        while True:
            if not self.connection.poll(max(0.0, deadline - time.monotonic())):
                raise TimeoutError
            answer = self.connection.recv_bytes()
            if answer != _VALIDATED:
                return pickle.loads(answer)
            on_validated()

    def stop(self) -> None:
        self.connection.close()  # its process reads EOF and exits
        self.process.join(5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


class _ValidationSlot:
    """One of the pool's validation slots, taken when made (waiting while none is free) and held until
    ``release``, which gives it back once however often it is called."""

    def __init__(self, slots: threading.Semaphore):
        slots.acquire()
        self._slots = slots
        self._held = True

    def release(self) -> None:
        if self._held:
            self._held = False
            self._slots.release()


class SubmissionPool:
    """``processes`` submission processes on the database of ``settings``, of which at most
    ``validating_at_once`` (default: all) validate at a time; ``submit`` is
    ``app.services.submissions.submit`` run in one of them, refusing an input that takes longer than
    ``settings.validation_time_limit_seconds``. ``session_factory`` (on the same database) is how the
    pool learns whether a lost process stored its input."""

    def __init__(
        self,
        settings: Settings,
        session_factory: sessionmaker[Session],
        processes: int,
        validating_at_once: int | None = None,
    ):
        if processes < 1:
            raise ValueError("a submission pool needs at least one process")
        self.settings = settings
        self.processes = processes
        self.validating_at_once = min(validating_at_once or processes, processes)
        self._validation_slots = threading.Semaphore(self.validating_at_once)
        self.time_limit_seconds = settings.validation_time_limit_seconds
        self._session_factory = session_factory
        self._context = fork_server_context()
        self._idle: queue.SimpleQueue[_SubmissionProcess] = queue.SimpleQueue()
        self._started: list[_SubmissionProcess] = []

    def start(self) -> None:
        """Starts the processes and waits until each has opened its database engine (the first start of
        the fork server imports the libraries, a second or two; then a process starts in milliseconds)."""
        members = [self._new_process() for _ in range(self.processes)]
        for member in members:
            member.wait_ready()
            self._idle.put(member)

    @property
    def pids(self) -> list[int]:
        return [member.process.pid for member in self._started if member.process.is_alive()]

    def submit(
        self,
        data: bytes,
        *,
        mode: Mode,
        principal: Principal,
        filename: str | None = None,
        content_type: str | None = None,
    ) -> AcceptedSubmission:
        submission_id = new_id()
        arguments = (submission_id, data, mode, principal, filename, content_type)
        # Taken before a process and never while one is held, so that no two requests wait on each other
        # (a second attempt, after a process lost once it had judged the input, validates without one: a
        # rare, short excess).
        slot = _ValidationSlot(self._validation_slots)  # waits while every slot validates an input
        member = self._idle.get()  # waits while every process is busy
        try:
            for attempt in (1, 2):
                try:
                    outcome = member.submit(arguments, self.time_limit_seconds, slot.release)
                    break
                except TimeoutError:
                    log.warning("a submission took longer than %g s; its process is replaced", self.time_limit_seconds)
                    member = self._replace(member)
                    outcome = self._stored_or(submission_id, self._too_slow(data))
                    break
                except (EOFError, OSError):  # the process died with the input
                    log.error("submission process %d died (attempt %d); replacing it", member.process.pid, attempt)
                    member = self._replace(member)
                    outcome = self._stored_or(submission_id, None)
                    if outcome is not None:
                        break
            else:
                raise SubmissionUnavailable("a submission process stopped while reading the input; try again")
        finally:
            slot.release()
            self._idle.put(member)
        if isinstance(outcome, Exception):
            raise outcome
        if isinstance(outcome, _Crash):
            raise SubmissionFailed(outcome.traceback)
        return outcome

    def _stored_or(self, submission_id: str, otherwise):
        """The submission a lost process stored (it committed before it was lost), or ``otherwise``."""
        stored = stored_submission(self._session_factory, submission_id)
        if stored is not None:
            log.warning("submission %s was stored before its process was lost: accepted", submission_id)
        return stored if stored is not None else otherwise

    def _too_slow(self, data: bytes) -> InputErrors:
        return InputErrors(
            [
                InputError(
                    "file",
                    len(data),
                    "validation_time_limit",
                    f"Reading and checking the input took longer than {self.time_limit_seconds:g} s; "
                    "it was not accepted.",
                )
            ]
        )

    def close(self) -> None:
        for member in self._started:
            member.stop()
        self._started.clear()

    def _new_process(self) -> _SubmissionProcess:
        member = _SubmissionProcess(self._context, self.settings)
        self._started.append(member)
        return member

    def _replace(self, lost: _SubmissionProcess) -> _SubmissionProcess:
        """A new process for ``lost``, which died or is still busy past the time limit (killed here)."""
        lost.process.kill()
        lost.stop()
        self._started.remove(lost)
        member = self._new_process()
        member.wait_ready()
        return member


def _serve(connection: Connection, settings: Settings) -> None:
    """A submission process: submits each input it is sent until its pipe closes."""
    import app.inputs  # noqa: F401 - preloaded by the fork server; else now, not with the first input
    from app.db.session import make_engine, make_session_factory

    # the API process checkpoints the WAL in the background: commits here never do
    engine = make_engine(
        settings.resolved_database_url, settings.sqlite_busy_timeout_seconds, background_checkpoints=True
    )
    session_factory = make_session_factory(engine)
    freeze_loaded_objects()
    connection.send_bytes(_READY)
    while True:
        try:
            submission_id, data, mode, principal, filename, content_type = pickle.loads(connection.recv_bytes())
        except EOFError:
            engine.dispose()
            return
        try:
            outcome = submit(
                session_factory, settings, data, mode=mode, principal=principal, filename=filename,
                content_type=content_type, submission_id=submission_id,
                on_validated=lambda: connection.send_bytes(_VALIDATED),
            )  # fmt: skip
        except OperationalError as unavailable:
            # the driver's own exception need not pickle; its message is what the API logs
            outcome = OperationalError(unavailable.statement, None, RuntimeError(str(unavailable.orig)))
        except _REFUSALS as refused:
            outcome = refused
        except Exception:  # noqa: BLE001 - reported to the API process, which answers it as a 500
            outcome = _Crash(traceback.format_exc())
        try:
            answer = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 - an outcome that does not pickle is a bug: reported as one
            answer = pickle.dumps(_Crash(traceback.format_exc()), protocol=pickle.HIGHEST_PROTOCOL)
        connection.send_bytes(answer)
