"""The tasks panel: every background job (processing, export) as a row with a progress bar, ETA,
cancel, an expandable log and its error line.

Jobs are worker processes (:class:`panocomp.app.pipeline.jobs.StageJob` running a ``panocomp``
subcommand that reports progress as JSON lines), so a crash there cannot take the editor down.
Their events arrive on the job's reader thread and cross to the UI thread through a Qt signal
(queued connection); nothing here ever waits on a process.
"""
from __future__ import annotations

import threading
import time

from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtWidgets import (QFrame, QHBoxLayout, QLabel, QPlainTextEdit, QProgressBar, QPushButton,
                               QScrollArea, QSizePolicy, QToolButton, QVBoxLayout, QWidget)

from panocomp.app.pipeline.jobs import (CANCELLED, DONE, FINAL_STATES, RUNNING, StageJob, process_argv,
                                        stale_stages)
from panocomp.engine.errors import PanocompError

from .document_binding import DocumentBinding

LOG_LINES = 2000          # a row keeps this many log lines
OUTER_STAGE = "process"   # the progress stage that counts a job's steps (app.pipeline.process)


class _Relay(QObject):
    """Carries a job's events from its reader thread to the UI thread."""

    event = Signal(object)


def _eta_text(seconds) -> str:
    if seconds is None or not seconds >= 0 or seconds == float("inf"):
        return ""
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d} left" if seconds >= 60 else f"{seconds} s left"


def _what(ev) -> str:
    """``stage · text`` of a progress event (one of them when they say the same)."""
    return " · ".join(dict.fromkeys(t for t in (ev.stage, ev.text) if t))


class JobRow(QFrame):
    """One job: title, state, progress bar, ETA, cancel, the log (folded) and the error line.
    ``finished(row, event)`` fires once, with the job's final ``state`` event (its ``state``:
    done / failed / cancelled; ``message``: why it failed)."""

    finished = Signal(object, object)
    progressed = Signal(float, str, str)    # the fraction done, what it does, the ETA text

    def __init__(self, title: str, argv: list[str], parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("job")
        self.setFrameShape(QFrame.StyledPanel)
        self.title, self.argv = title, list(argv)
        self.state = "starting"
        self.last_event = None
        self._outer: tuple[float, float] | None = None
        self._inner = 0.0
        self._stage: str | None = None             # the step the log last named
        self.started = time.monotonic()
        self.finished_at: float | None = None      # when its final state arrived (monotonic)
        self._relay = _Relay(self)
        self._relay.event.connect(self.handle, Qt.QueuedConnection)

        self.name = QLabel(f"<b>{title}</b>")
        self.status = QLabel("starting…")
        self.status.setObjectName("job_status")
        self.eta = QLabel("")
        self.eta.setObjectName("job_eta")
        self.bar = QProgressBar()
        self.bar.setRange(0, 1000)
        self.bar.setValue(0)
        self.bar.setTextVisible(True)
        self.bar.setFormat("%p %")
        self.cancel_button = QToolButton()
        self.cancel_button.setText("Cancel")
        self.cancel_button.setObjectName("job_cancel")
        self.cancel_button.clicked.connect(self.cancel)
        self.log_button = QToolButton()
        self.log_button.setText("Log")
        self.log_button.setCheckable(True)
        self.log_button.setObjectName("job_log_toggle")
        self.log = QPlainTextEdit()
        self.log.setObjectName("job_log")
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(LOG_LINES)
        self.log.setVisible(False)
        self.log.setMinimumHeight(90)
        self.log_button.toggled.connect(self.log.setVisible)
        self.error = QLabel("")
        self.error.setObjectName("job_error")
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #d9534f;")
        self.error.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.error.setVisible(False)

        # what changes while the job runs never widens the row: a wider dock would resize the viewport
        for label in (self.name, self.status):
            label.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.name.setToolTip(title)
        self.eta.setFixedWidth(self.eta.fontMetrics().horizontalAdvance("00:00 left") + 8)
        self.eta.setAlignment(Qt.AlignRight | Qt.AlignVCenter)
        top = QHBoxLayout()
        top.addWidget(self.name, 1)
        top.addWidget(self.eta)
        mid = QHBoxLayout()
        mid.addWidget(self.bar, 1)
        mid.addWidget(self.cancel_button)
        mid.addWidget(self.log_button)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 4, 6, 4)
        lay.setSpacing(3)
        lay.addLayout(top)
        lay.addLayout(mid)
        lay.addWidget(self.status)
        lay.addWidget(self.error)
        lay.addWidget(self.log)
        self.job = StageJob(self.argv, self._relay.event.emit)

    def start(self) -> None:
        self.job.start()

    def cancel(self) -> None:
        if self.running:
            self.status.setText("cancelling…")
            self.cancel_button.setEnabled(False)
            self.job.cancel()

    @property
    def running(self) -> bool:
        return self.state in ("starting", "running")

    def handle(self, ev) -> None:
        """One :class:`~panocomp.app.pipeline.jobs.JobEvent` of the job, on the UI thread."""
        if ev.kind == "progress":
            self._progress(ev)
        elif ev.kind == "log":
            self.log.appendPlainText(ev.text)
        elif ev.kind == "error":
            self.log.appendPlainText(f"error: {ev.message}")
        elif ev.kind == "state":
            if ev.state == RUNNING:
                self.state = "running"
                self.status.setText("running…")
            elif ev.state in FINAL_STATES:
                self._finish(ev)

    def _progress(self, ev) -> None:
        if ev.stage == OUTER_STAGE:                 # `process` counts its steps (proxy, track, light)
            self._outer = (ev.done, ev.total)
            self._inner = 0.0
            return
        if ev.stage != self._stage:                 # each step in the log as it starts
            self._stage = ev.stage
            t = int(time.monotonic() - self.started)
            self.log.appendPlainText(f"[{t // 60}:{t % 60:02d}] {_what(ev)}")
        inner = min(max(ev.done / ev.total, 0.0), 1.0) if ev.total > 0 else 0.0
        self._inner = inner
        if self._outer is not None and self._outer[1] > 0:
            fraction = min((self._outer[0] + inner) / self._outer[1], 1.0)
        else:
            fraction = inner
        # QProgressBar.setValue repaints at once, once per progress event (in a window composed with
        # OpenGL, as one holding a QOpenGLWidget is, 47 ms each: bench/results/editor.md): with
        # updates off around it, the repaint joins the next queued one
        self.bar.setUpdatesEnabled(False)
        self.bar.setValue(int(round(1000 * fraction)))
        self.bar.setUpdatesEnabled(True)
        self.status.setText(_what(ev))
        self.eta.setText(_eta_text(ev.eta_s))       # of this step (its name is in the status line)
        self.progressed.emit(fraction, self.status.text(), self.eta.text())

    def _finish(self, ev) -> None:
        if not self.running:
            return
        self.state, self.last_event = ev.state, ev
        self.cancel_button.setEnabled(False)
        self.eta.setText("")
        self.finished_at = time.monotonic()
        elapsed = self.finished_at - self.started
        if ev.state == DONE:
            self.bar.setValue(1000)
            self.status.setText(f"done in {elapsed:.1f} s")
        elif ev.state == CANCELLED:
            self.status.setText("cancelled")
        else:
            self.status.setText("failed")
            self.error.setText(ev.message or "the job failed")
            self.error.setVisible(True)
        self.finished.emit(self, ev)


class TasksPanel(QWidget):
    """The background jobs. ``process()`` brings the project's stale stages up to date in a worker
    (``panocomp process`` skips what is cached); when it finishes the document's
    ``notify_results()`` tells the viewport and panels. Which stages are stale is worked out on a
    thread (the first look hashes the video), so opening a long video never stalls the UI."""

    job_started = Signal(object)           # JobRow
    job_finished = Signal(object, object)  # JobRow, its final state event
    stale_known = Signal(object)           # the stale stages (list), or the reason none are known (str)

    def __init__(self, context, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("tasks_panel")
        self.context = context
        self.rows: list[JobRow] = []
        self.process_row: JobRow | None = None
        self.stale: list[str] | None = None         # None: not known (yet)
        self._generation = 0
        self._stale_relay = _Relay(self)
        self._stale_relay.event.connect(self._stale_result, Qt.QueuedConnection)

        self.process_button = QPushButton("Process")
        self.process_button.setObjectName("process_button")
        self.process_button.setToolTip("Bring tracking, SfM and lighting up to date in a background "
                                       "process (only the stages whose inputs changed run)")
        self.process_button.clicked.connect(self.process)
        self.stale_label = QLabel("")
        self.stale_label.setObjectName("stale_label")
        self.stale_label.setWordWrap(True)
        self.stale_label.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.clear_button = QToolButton()
        self.clear_button.setText("Clear finished")
        self.clear_button.clicked.connect(self.clear_finished)
        head = QHBoxLayout()
        head.addWidget(self.process_button)
        head.addWidget(self.stale_label, 1)
        head.addWidget(self.clear_button)

        self.list = QWidget()
        self.list_layout = QVBoxLayout(self.list)
        self.list_layout.setContentsMargins(0, 0, 0, 0)
        self.empty = QLabel("No background jobs yet.")
        self.empty.setAlignment(Qt.AlignCenter)
        self.empty.setEnabled(False)
        self.list_layout.addWidget(self.empty)
        self.list_layout.addStretch(1)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(self.list)
        scroll.setFrameShape(QFrame.NoFrame)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(head)
        lay.addWidget(scroll, 1)
        self.setSizePolicy(QSizePolicy.Preferred, QSizePolicy.Expanding)
        self._binding = DocumentBinding(context, self, {"saved": self._saved,
                                                        "settings_changed": self._settings_changed},
                                        on_document=lambda doc: self.refresh())

    # -- jobs -------------------------------------------------------------------------------------

    def run(self, title: str, argv: list[str]) -> JobRow:
        """Start ``panocomp ARGV`` as a background job shown in a new row."""
        row = JobRow(title, argv, self.list)
        self.rows.append(row)
        self.empty.setVisible(False)
        self.list_layout.insertWidget(self.list_layout.count() - 1, row)
        row.finished.connect(self._finished)
        row.start()
        self.job_started.emit(row)
        return row

    @property
    def running(self) -> list[JobRow]:
        return [r for r in self.rows if r.running]

    def cancel_all(self) -> None:
        for row in self.running:
            row.cancel()

    def clear_finished(self) -> None:
        for row in [r for r in self.rows if not r.running]:
            self.rows.remove(row)
            row.setParent(None)
            row.deleteLater()
        self.empty.setVisible(not self.rows)

    def process(self) -> JobRow | None:
        """Run the stale stages of the open project in a worker, saved first (the worker reads
        project.json). None when everything is known to be up to date or processing runs."""
        doc = self.context.document
        if doc is None or self.processing:
            return None
        if doc.dirty:
            try:
                doc.save()
            except (PanocompError, OSError) as exc:
                self.context.error.emit(f"not processed: the project could not be saved first ({exc})")
                return None
            self.context.undo_stack.setClean()
            self.stale = None
        if self.stale == []:
            self.context.status_message.emit("every stage is up to date")
            return None
        title = "Process" + (": " + ", ".join(self.stale) if self.stale else "")
        self.process_row = self.run(title, process_argv(doc.project))
        self.refresh()
        return self.process_row

    @property
    def processing(self) -> bool:
        return self.process_row is not None and self.process_row.running

    def _finished(self, row: JobRow, ev) -> None:
        if row is self.process_row:
            doc = self.context.document
            if doc is not None:
                doc.notify_results()       # even a failed run may have finished a stage
            self.stale = None
            self.refresh()
        if ev.state == DONE:
            self.context.status_message.emit(f"{row.title}: done")
        elif ev.state == CANCELLED:
            self.context.status_message.emit(f"{row.title}: cancelled")
        else:
            self.context.error.emit(f"{row.title}: {row.error.text()}")
        self.job_finished.emit(row, ev)

    # -- the stale stages -------------------------------------------------------------------------

    def refresh(self) -> None:
        """Update the button and the line beside it; find the stale stages (on a thread)."""
        doc = self.context.document
        self.process_button.setEnabled(doc is not None and not self.processing)
        self._generation += 1
        if doc is None:
            self.stale = None
            self.stale_label.setText("")
            return
        if self.processing:
            self.stale_label.setText("processing…")
            return
        self.stale_label.setText("checking what needs processing…")
        generation, project = self._generation, doc.project.model_copy()   # edits go on meanwhile
        threading.Thread(target=self._find_stale, args=(generation, project), daemon=True,
                         name="stale-stages").start()

    def _find_stale(self, generation: int, project) -> None:
        try:
            result = stale_stages(project)
        except (PanocompError, OSError) as exc:
            result = str(exc)
        except Exception as exc:           # a bug must not reach the thread's top
            result = f"could not check the stages: {type(exc).__name__}: {exc}"
        self._stale_relay.event.emit((generation, result))

    def _stale_result(self, item) -> None:
        generation, result = item
        if generation != self._generation:
            return                              # the document or its settings changed since
        self.stale = result if isinstance(result, list) else None
        if isinstance(result, str):
            self.stale_label.setText(result)
        elif result:
            self.stale_label.setText("to run: " + ", ".join(result))
        else:
            self.stale_label.setText("every stage is up to date")
        self.stale_known.emit(result)

    def _saved(self, _path) -> None:
        if not self.processing:
            self.refresh()

    def _settings_changed(self, _keys) -> None:
        if not self.processing:
            self._generation += 1
            self.stale = None
            self.stale_label.setText("settings changed: Process saves and re-runs what they affect")
