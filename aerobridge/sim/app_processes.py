"""The two applications as child processes: started, killed as a crash kills them, started again.

The fault schedule's ``app_kill`` acts through ``kill`` (SIGKILL: no handler runs, no log line
is written, the autopilot and the payload board are left to their own failsafes) and, when the
fault ends, ``restart`` (the same command, the same config and data folder: what systemd's
``Restart=on-failure`` does on a vehicle).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Mapping, Sequence
from pathlib import Path

from aerobridge.log import get_logger

_log = get_logger("sim.orchestrate")


class AppProcesses:
    def __init__(
        self, commands: Mapping[str, Sequence[str]], env: Mapping[str, str], cwd: Path
    ) -> None:
        self.commands = {name: list(cmd) for name, cmd in commands.items()}
        self.env = dict(env)
        self.cwd = cwd
        self.procs: dict[str, asyncio.subprocess.Process] = {}
        self.down: set[str] = set()  # killed, to be started again
        self.kills: dict[str, int] = {}
        self.starts: dict[str, int] = {}
        self._restarts: set[asyncio.Task[None]] = set()

    async def start(self, name: str) -> None:
        # Appended: a restarted app's console follows its crashed predecessor's.
        with (self.cwd / f"{name}.out").open("ab") as out:
            proc = await asyncio.create_subprocess_exec(
                *self.commands[name],
                stdout=out,
                stderr=asyncio.subprocess.STDOUT,
                env=self.env,
                cwd=self.cwd,
            )
        self.procs[name] = proc
        self.starts[name] = self.starts.get(name, 0) + 1
        self.down.discard(name)
        _log.info("sim.process.started", name=name, pid=proc.pid, cmd=self.commands[name])

    def kill(self, name: str) -> None:
        """SIGKILL ``name`` now, as a crash would (a no-op for a process already gone)."""
        proc = self.procs.get(name)
        if proc is None or proc.returncode is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        self.down.add(name)
        self.kills[name] = self.kills.get(name, 0) + 1
        _log.warning("sim.process.killed", name=name, pid=proc.pid)

    def restart(self, name: str) -> None:
        """Start ``name`` again (in the background: the fault schedule is not async)."""
        if name not in self.down:
            return
        task = asyncio.get_running_loop().create_task(self._restart(name))
        self._restarts.add(task)
        task.add_done_callback(self._restarts.discard)

    async def _restart(self, name: str) -> None:
        old = self.procs.get(name)
        if old is not None:
            with contextlib.suppress(ProcessLookupError):
                await old.wait()
        await self.start(name)

    def exited(self, name: str) -> bool:
        """Gone for good: exited and not waiting to be started again."""
        proc = self.procs.get(name)
        return proc is not None and proc.returncode is not None and name not in self.down

    def running(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.returncode is None]

    def pending(self) -> bool:
        return bool(self.down)

    async def settle(self) -> None:
        """Let a restart under way finish (so that stopping finds every process)."""
        for task in list(self._restarts):
            with contextlib.suppress(asyncio.CancelledError):
                await task
