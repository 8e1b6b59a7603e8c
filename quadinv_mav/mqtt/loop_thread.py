"""An asyncio event loop in its own thread, for the MQTT side of a flight.

The broker client (paho's socket reads and writes, QoS bookkeeping), JSON decoding and the
validation of commands run there, so none of it runs in, or waits for, the flight's event
loop. The owner calls into it with :meth:`LoopThread.call` (awaitable from the owner's loop;
cancelling the await cancels the call) and the thread calls back with
``asyncio.run_coroutine_threadsafe(coro, owner_loop)``.

Both threads share the interpreter lock: pure-Python work here yields it to the flight's
thread at least every switch interval (``sys.getswitchinterval()``, 5 ms), and the flight's
loop waits only when it wants the lock back at that moment. docs/MQTT.md has the measured
cost ("Isolation").
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import threading
from collections.abc import Coroutine
from typing import Any, TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")


class LoopThread:
    """``start()``, ``await call(coro)`` any number of times, then ``await stop()``."""

    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._started = False

    def _main(self) -> None:
        loop = self.loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_forever()
        finally:
            # whatever is left (a task that ignored its cancellation) is cancelled and waited
            # for here, so the loop closes cleanly
            pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
            for t in pending:
                t.cancel()
            if pending:
                loop.run_until_complete(asyncio.wait(pending, timeout=1.0))
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    def start(self) -> None:
        self._thread.start()
        self._started = True

    def submit(self, coro: Coroutine[Any, Any, T]) -> concurrent.futures.Future[T]:
        """Run ``coro`` in the thread's loop; the future is thread-safe."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop)

    async def call(self, coro: Coroutine[Any, Any, T]) -> T:
        """Run ``coro`` in the thread's loop and await its result from the caller's loop."""
        return await asyncio.wrap_future(self.submit(coro))

    @property
    def is_alive(self) -> bool:
        return self._thread.is_alive()

    async def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop (its tasks cancelled) and wait for the thread, without blocking the
        caller's loop."""
        if not self._started:
            self.loop.close()
            return
        if self._thread.is_alive():
            self.loop.call_soon_threadsafe(self.loop.stop)
            await asyncio.to_thread(self._thread.join, timeout_s)
        if self._thread.is_alive():
            log.error("mqtt: thread %s did not stop within %.1f s", self._thread.name,
                      timeout_s)
