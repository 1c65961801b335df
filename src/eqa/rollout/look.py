"""Look before answering: when a navigator stops, turn to face the question's object.

A learned navigator stops near the question's object but often not facing it: the answerer reads
the last 5 frames, and in a fifth of LSTM+Q-PPO's T-10 test episodes the object covers under 1%
of every one of them; from T-30 it often stops in the next room, the object in sight through a
door. :class:`LookAgent` wraps any navigator. Until the navigator chooses stop it acts exactly
as the navigator does; from then on it sees through the modular navigator's perception network
(:class:`~eqa.rollout.modular.CnnPerception` on the agent's own RGB frame; nothing from the
simulator) and

- where that network marks at least :data:`LOOK_PIXELS` of the question's category, turns toward
  their mean bearing; once they are straight ahead, walks toward them while they lie farther than
  :data:`APPROACH_DEPTH` (at most :data:`APPROACH_STEPS` steps, until it bumps
  :data:`APPROACH_BUMPS` times), then turns one step each way and back (:data:`DWELL`, so that
  all 5 answer frames show the object) and stops;
- where it marks none, sweeps left for one full turn and stops where it began (given ``then``,
  a modular navigator, it hands over there instead: :data:`SEARCH_SUFFIX`).

Centring turns toward the object until its bearing is within half a turn; where the next turn
would undo the last one (the mask's mean bearing jumps across the centre as the object's edge
enters or leaves the frame), it is as centred as turns can make it and holds the view there
(:data:`REVERSAL_HOLDS`). It has no rule of its own for the action limit: an episode whose look
is still going at the limit runs out, and does not count as stopped.

Questions about a room (no object category) stop where the navigator stopped. Rows are the
navigator's row name with :data:`LOOK_SUFFIX` ("LSTM+Q-PPO+Look"); docs/NAVIGATION.md item 6
has what it changed on val and test.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from eqa.params import AGENT
from eqa.rollout.agents import Agent
from eqa.rollout.modular import TARGET_PIXELS, ModularAgent, sighting
from eqa.sim.agent import FORWARD, N_HEADINGS, STOP, TURN_LEFT, TURN_RIGHT

LOOK_SUFFIX = "+Look"  # a row of LookAgent over the navigator of the row before it
SEARCH_SUFFIX = "+Search"  # LookAgent that hands a fruitless sweep to the modular navigator
SWEPT = -1  # LookAgent._look: a whole sweep marked nothing
LOOK_PIXELS = TARGET_PIXELS  # target pixels (perception's resolution) that make a sighting
LOOK_ACTIONS = 2 * N_HEADINGS  # at most: a full sweep, and back to the likeliest heading
CENTRE = math.radians(AGENT.turn_deg / 2)  # "straight ahead": within half a turn
# Once centred, turn one step each way and back, so that all 5 answer frames show the object.
DWELL = (TURN_LEFT, TURN_RIGHT, TURN_RIGHT, TURN_LEFT)
# Centred on an object farther than APPROACH_DEPTH (m, the median planar distance of its
# pixels), walk toward it, for at most APPROACH_STEPS steps and until it bumps twice (0: never).
APPROACH_DEPTH = 2.0
APPROACH_STEPS = 12
APPROACH_BUMPS = 2
# A search row hands a fruitless sweep to its modular navigator only where the floor within
# ROOM_RADIUS of the stop scores under this share of the best its question's rooms allow (the
# stop is not in a room the question wants; 0: always hand over).
STAY_IN_ROOM = 0.0
# Centring: a turn that would undo the previous centring turn holds the view instead (False:
# it turns on, and could swing left-right until the look's turns run out; docs/NAVIGATION.md
# item 22).
REVERSAL_HOLDS = True
# Measured, off: a step of the approach forgets the last centring turn, so a turn back after
# it centres again instead of holding (docs/NAVIGATION.md item 22).
APPROACH_CLEARS_TURN = False
# Measured, off: after a sweep that found nothing sure, turn back to the heading where the weak
# target (the perception's probability at least 0.2) covered the most pixels, and dwell there.
WEAK_RETURN = False


def base_row(row: str) -> str:
    """The row of the navigator a look or search row wraps ("LSTM+Q-PPO+Look" -> "LSTM+Q-PPO")."""
    for suffix in (LOOK_SUFFIX, SEARCH_SUFFIX):
        if row.endswith(suffix):
            return row[: -len(suffix)]
    return row


class LookAgent(Agent):
    """``inner`` navigates; once it stops, face what ``perception`` takes for the object.

    The module's docstring has the rule. Only object questions go on (a room question stops
    where ``inner`` stopped). The runner sets :attr:`viewer`: a function from episode slots to
    their current frames and poses ([x, y, heading]).
    """

    def __init__(
        self,
        inner: Agent,
        perception,
        then: ModularAgent | None = None,
    ):
        """Wrap ``inner``; ``perception`` as the modular navigator's.

        ``then``: where a whole sweep marks nothing, this modular navigator (its map made of
        the sweep's frames, its heading prior the heading where ``inner`` stopped) searches
        with the actions left, goes to the object it finds and faces it (a search row; its
        frames need depth).
        """
        super().__init__()
        self.inner = inner
        self.perception = perception
        self.then = then
        self.needs_features = inner.needs_features
        self.viewer: Callable[[np.ndarray], tuple[list, list]] | None = None

    def start(self, tokens, first_prev=None, categories=None, relations=None, wanted=None):
        """Begin the episodes; ``categories``: per episode, the question's object (-1: none).

        ``relations``: per episode, whether the question asks what stands beside its object;
        ``wanted``: the rooms each question wants, for ``then``'s room lure
        (:func:`eqa.rollout.rooms.wanted_rooms`).
        """
        super().start(tokens, first_prev)
        self.inner.start(tokens, first_prev)
        self.categories = np.asarray(categories if categories is not None else [-1] * self.n)
        if self.then is not None:
            rel = list(relations) if relations is not None else [False] * self.n
            cats = [int(c) for c in self.categories]
            self.then.start(tokens, first_prev, categories=cats, relations=rel, wanted=wanted)
        self.after = np.zeros(self.n, dtype=bool)  # inner has stopped: the look acts
        self.searching = np.zeros(self.n, dtype=bool)  # handed over to ``then``
        self.dwell = np.full(self.n, -1)  # index into DWELL once it holds the view
        self.looked = np.zeros(self.n, dtype=int)  # look turns taken (DWELL aside)
        self.turned = np.zeros(self.n, dtype=int)  # the last centring turn (0: none yet)
        self.seen = np.zeros(self.n, dtype=bool)  # the object was marked in some look frame
        self.rel = np.zeros(self.n, dtype=int)  # heading (turns, mod N_HEADINGS) from the stop
        self.swept = np.zeros(self.n, dtype=int)  # sweep turns taken
        self.approached = np.zeros(self.n, dtype=int)  # steps toward the object
        self.bumps = np.zeros(self.n, dtype=int)  # collisions while approaching
        self.weak = np.zeros((self.n, N_HEADINGS), dtype=int)  # weak pixels per heading

    def reads_features(self, idx: np.ndarray) -> np.ndarray:
        """Only episodes whose navigator still acts: the look reads its viewer's frames."""
        return ~self.after[np.asarray(idx)] & self.inner.needs_features

    def hierarchy(self, i: int):
        """The inner navigator's decisions (PACMAN), where it records them; else None."""
        record = getattr(self.inner, "hierarchy", None)
        return record(i) if record is not None else None

    def bumped(self, i: int) -> None:
        """Episode ``i``'s last forward move collided (counted once ``inner`` has stopped)."""
        if not self.after[i]:
            return
        self.bumps[i] += 1
        if self.then is not None and self.searching[i]:
            self.then.bumped(i)

    def _act(self, idx, feats, forced):
        if forced is not None:
            return self.inner.step(idx, feats, forced)
        out = np.full(len(idx), STOP, dtype=np.int64)
        free = ~self.after[idx]
        if free.any():
            sub = None if feats is None else feats[torch.from_numpy(free)]
            out[free] = self.inner.step(idx[free], sub)
        stops = free & (out == STOP) & (self.categories[idx] >= 0)
        self.after[idx[stops]] = True
        going = self.after[idx]
        holding = going & (self.dwell[idx] >= 0)
        for k in np.flatnonzero(holding):
            out[k] = self._held(idx[k])
        rest = going & ~holding
        if rest.any():
            if self.viewer is None:
                raise RuntimeError("LookAgent needs its viewer set by the runner")
            sel = idx[rest]
            frames, poses = self.viewer(sel)
            out[rest] = self._after(sel, frames, poses)
        return out

    def _after(self, idx, frames, poses):
        """The actions of episodes ``idx`` whose navigator has stopped and that hold no view."""
        out = np.full(len(idx), STOP, dtype=np.int64)
        looking = ~self.searching[idx]
        if self.then is not None:
            self.then.observe(idx, frames, poses)  # the map grows from the sweep on
        if looking.any():
            sel = idx[looking]
            picked = [frames[k] for k in np.flatnonzero(looking)]
            depth, mask, _, _, weak = self.perception(picked, list(self.categories[sel]))
            if weak is None:
                weak = mask
            out[looking] = [
                self._look(i, sighting(m, d, LOOK_PIXELS), int(w.sum()))
                for i, m, d, w in zip(sel, mask, depth, weak, strict=True)
            ]
        swept = looking & (out == SWEPT)
        out[swept] = STOP
        if self.then is not None:
            if STAY_IN_ROOM:  # stopped in a room the question wants: stay, do not search
                for k in np.flatnonzero(swept):
                    # NaN (no floor seen) searches
                    swept[k] = not self.then.room_here(int(idx[k])) >= STAY_IN_ROOM
            self.searching[idx[swept]] = True
            search = self.searching[idx]
            if search.any():
                acts = self.then.step(idx[search], None)
                out[search] = [
                    self._hold(i) if a == STOP else int(a)
                    for i, a in zip(idx[search], acts, strict=True)
                ]
        return list(out)

    def _hold(self, i: int) -> int:
        """Facing the object: the first of the DWELL turns (stop where there are none)."""
        if not DWELL:
            return STOP
        self.dwell[i] = 0
        return self._held(i)

    def _held(self, i: int) -> int:
        k = self.dwell[i]
        self.dwell[i] += 1
        return DWELL[k] if k < len(DWELL) else STOP

    def _look(self, i: int, seen: tuple[float, float] | None, weak: int) -> int:
        """The next look action of episode ``i``: its frame's :func:`sighting`, weak pixels."""
        if self.looked[i] >= LOOK_ACTIONS:
            return STOP
        if seen is not None:
            bearing, dist = seen
            self.seen[i] = True
            if abs(bearing) <= CENTRE:
                if (
                    dist > APPROACH_DEPTH
                    and self.approached[i] < APPROACH_STEPS
                    and self.bumps[i] < APPROACH_BUMPS
                ):
                    self.approached[i] += 1
                    if APPROACH_CLEARS_TURN:  # the bearing changes as it walks
                        self.turned[i] = 0
                    return FORWARD
                return self._hold(i)
            action = TURN_LEFT if bearing > 0 else TURN_RIGHT
            if REVERSAL_HOLDS and self.turned[i] not in (0, action):
                return self._hold(i)  # the turn would undo the last: centred as turns allow
            self.turned[i] = action
        elif self.seen[i]:
            return STOP  # lost it while centring
        elif self.swept[i] < N_HEADINGS:
            self.weak[i, self.rel[i]] = weak
            self.swept[i] += 1
            action = TURN_LEFT
        elif not WEAK_RETURN:
            return SWEPT  # a whole turn and nothing sure: back where it stopped
        else:  # a whole turn and nothing sure: back to where the weak target was largest
            best = int(np.argmax(self.weak[i]))
            if self.weak[i, best] < LOOK_PIXELS:
                return STOP
            turns = (best - self.rel[i]) % N_HEADINGS  # left turns to get there
            if turns == 0:
                return self._hold(i)
            action = TURN_LEFT if turns <= N_HEADINGS // 2 else TURN_RIGHT
        self.rel[i] = (self.rel[i] + (1 if action == TURN_LEFT else -1)) % N_HEADINGS
        self.looked[i] += 1
        return action
