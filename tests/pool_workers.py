"""Small workers for the WorkerPool tests: stdlib only, so that a spawned process starts fast."""

import os
import signal


class Picky(Exception):
    """An exception that pickles but cannot be rebuilt from its pickle (a required argument)."""

    def __init__(self, what: str, why: str):
        super().__init__(what)
        self.why = why


class Squarer:
    """Squares its jobs; a job of -1 kills its own process, -2 raises, -3 raises a Picky, 0
    takes 0.3 s."""

    def __init__(self, offset: int = 0):
        self.offset = offset

    def run(self, job: int) -> tuple[int, int]:
        if job == -1:
            os.kill(os.getpid(), signal.SIGKILL)
        if job == -2:
            raise KeyError("job -2 is refused")
        if job == -3:
            raise Picky("job -3", "is picky")
        if job == 0:
            import time

            time.sleep(0.3)
        return job * job + self.offset, os.getpid()


class Unbuildable:
    """A worker whose constructor fails after a random pause, as a missing checkpoint does."""

    def __init__(self):
        import random
        import time

        time.sleep(random.random() * 0.2)
        # a long message: sending it back takes long enough for the other failure to end the pool
        raise FileNotFoundError("no such checkpoint: missing.pt" + " " * (8 << 20))

    def run(self, job: int) -> int:  # never reached
        return job
