"""The API's validation processes: ``prepare_input`` run beside the event loop.

Validation and the canonical form are CPU-bound Python (~10 ms for a JSON case, ~250 ms for a
workbook). In the API process they would hold its one interpreter lock: every other request waits,
and one core is used however many there are. A ``ValidationPool`` keeps ``processes`` spawned
processes, each on its own pipe: a request takes an idle process, sends it the input and waits (the
lock released) for the prepared input or the ``InputErrors``. One pipe per process and no helper
threads: ``concurrent.futures.ProcessPoolExecutor`` passes each call through two queues and two
helper threads, measured at 4 ms more per call than this on a 450 kB case.

A process that dies (killed, out of memory) is replaced and the input tried once more on the new one;
if that dies too the input is not judged (``ValidationUnavailable``: 503, try again). An input whose
validation takes longer than the time limit is refused (``InputErrors``, rule
``validation_time_limit``: 422) and its process is killed and replaced. A process exits when the API
process closes its pipe, or dies with it.
"""

from __future__ import annotations

import logging
import multiprocessing
import pickle
import queue
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection

from app.inputs.errors import InputError, InputErrors
from app.memory import freeze_loaded_objects
from app.services.submissions import Mode, PreparedInput, prepare_input

log = logging.getLogger("co2ta.validation")
_READY = b"ready"


class ValidationUnavailable(RuntimeError):
    """The validation process died over the input twice (on two processes): try again later."""


class ValidationFailed(RuntimeError):
    """``prepare_input`` raised something other than ``InputErrors`` in a validation process: a bug,
    answered as any unexpected error (500 with an error id); the process's traceback is the message."""


@dataclass(frozen=True)
class _Crash:
    traceback: str


class _Validator:
    """One validation process and the API's end of its pipe."""

    def __init__(self, context):
        self.connection, child_end = context.Pipe()
        self.process = context.Process(target=_serve, args=(child_end,), name="co2ta-validation", daemon=True)
        self.process.start()
        child_end.close()  # the child's copy is its own: a dead child then reads as EOF here
        if self.connection.recv_bytes() != _READY:
            raise RuntimeError("a validation process did not start")

    def prepare(self, arguments: tuple, time_limit_seconds: float) -> PreparedInput | InputErrors | _Crash:
        """The outcome, or ``TimeoutError`` when there is none within ``time_limit_seconds``."""
        self.connection.send_bytes(pickle.dumps(arguments, protocol=pickle.HIGHEST_PROTOCOL))
        if not self.connection.poll(time_limit_seconds):
            raise TimeoutError
        return pickle.loads(self.connection.recv_bytes())

    def stop(self) -> None:
        self.connection.close()  # its process reads EOF and exits
        self.process.join(5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


class ValidationPool:
    """``processes`` validation processes; ``prepare`` is ``prepare_input`` run in one of them, refusing
    an input that takes longer than ``time_limit_seconds``."""

    def __init__(self, processes: int, time_limit_seconds: float):
        if processes < 1:
            raise ValueError("a validation pool needs at least one process")
        self.processes = processes
        self.time_limit_seconds = time_limit_seconds
        self._context = multiprocessing.get_context("spawn")
        self._idle: queue.SimpleQueue[_Validator] = queue.SimpleQueue()
        self._started: list[_Validator] = []

    def start(self) -> None:
        """Starts the processes and waits until each has imported the input layer (a second or two)."""
        for _ in range(self.processes):
            self._idle.put(self._new_validator())

    @property
    def pids(self) -> list[int]:
        return [validator.process.pid for validator in self._started if validator.process.is_alive()]

    def prepare(
        self, data: bytes, *, mode: Mode, filename: str | None = None, content_type: str | None = None
    ) -> PreparedInput:
        arguments = (data, mode, filename, content_type)
        validator = self._idle.get()  # waits while every process is busy
        try:
            for attempt in (1, 2):
                try:
                    outcome = validator.prepare(arguments, self.time_limit_seconds)
                    break
                except TimeoutError:
                    log.warning("validation took longer than %g s; its process is replaced", self.time_limit_seconds)
                    validator = self._replace(validator)
                    raise self._too_slow(data) from None
                except (EOFError, OSError):  # the process died with the input
                    log.error("validation process %d died (attempt %d); replacing it", validator.process.pid, attempt)
                    validator = self._replace(validator)
            else:
                raise ValidationUnavailable("a validation process stopped while reading the input; try again")
        finally:
            self._idle.put(validator)
        if isinstance(outcome, InputErrors):
            raise outcome
        if isinstance(outcome, _Crash):
            raise ValidationFailed(outcome.traceback)
        return outcome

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
        for validator in self._started:
            validator.stop()
        self._started.clear()

    def _new_validator(self) -> _Validator:
        validator = _Validator(self._context)
        self._started.append(validator)
        return validator

    def _replace(self, lost: _Validator) -> _Validator:
        """A new process for ``lost``, which died or is still busy past the time limit (killed here)."""
        lost.process.kill()
        lost.stop()
        self._started.remove(lost)
        return self._new_validator()


def _serve(connection: Connection) -> None:
    """A validation process: prepares each input it is sent until its pipe closes."""
    import app.inputs  # noqa: F401 - loaded before the first input, so that it does not wait for it

    freeze_loaded_objects()
    connection.send_bytes(_READY)
    while True:
        try:
            data, mode, filename, content_type = pickle.loads(connection.recv_bytes())
        except EOFError:
            return
        try:
            outcome = prepare_input(data, mode=mode, filename=filename, content_type=content_type)
        except InputErrors as errors:
            outcome = errors
        except Exception:  # noqa: BLE001 - reported to the API process, which answers it as a 500
            outcome = _Crash(traceback.format_exc())
        connection.send_bytes(pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL))
