"""One peer per session and direction: each daemon follows the peer instance it bound to.

Every daemon instance announces itself with ``SessionStart(session, role, epoch)`` at start
and every second after (so a peer that starts later still learns it), and every kinematic
sample it sends carries :func:`shared.keys.instance_tag` of its session and epoch. A receiver
binds to the first instance of the other role it hears and from then on accepts only samples
with that instance's tag:

- a ``SessionStart`` from another epoch while the bound peer is alive (a sample or an
  announcement of it within ``timeout_ns``) is **rejected**: counted, reported, its samples
  dropped. On the remote that is a second operator (it must never steer the robot); on the
  operator a second or forged remote (it must never move the twin);
- the bound peer leaves explicitly with ``SessionStop(..., epoch)``: the remote holds the robot
  until the next operator announces itself (a hand-over);
- a bound peer silent for ``timeout_ns`` (crashed, restarted, its machine gone) is replaced by
  the next announcement (**takeover**): a restarted remote, or an operator after a crash; the
  robot has been holding on its watchdog since the silence began.

This is an integrity rule among authenticated peers, not authentication: without the TLS and
access control of ``docs/security.md`` a peer on the network can copy a tag it observed. The
tag is 16 bits (the kinematic wire format's field): two instances of one session collide with
probability 1/65 536, and are then not told apart.
"""

from __future__ import annotations

from collections.abc import Callable, MutableMapping
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol, TypeVar

from shared.keys import instance_tag
from shared.wire.messages import drop_malformed


class _Tagged(Protocol):
    @property
    def session_tag(self) -> int: ...


S = TypeVar("S", bound=_Tagged)


class Announce(Enum):
    """What a peer's ``SessionStart`` did to the binding."""

    BOUND = "bound"  # no peer was bound: this one now is
    REFRESHED = "refreshed"  # the bound peer announced itself again
    REJECTED = "rejected"  # another peer is bound and alive
    TAKEOVER = "takeover"  # the bound peer had gone silent: this one replaces it


@dataclass
class PeerBinding:
    """A receiver's binding to one peer instance (pure: times in, decisions out)."""

    session: str
    timeout_ns: int
    epoch: int | None = None
    tag: int | None = None
    last_seen_ns: int | None = None
    rejected: int = 0
    takeovers: int = 0

    @property
    def bound(self) -> bool:
        return self.epoch is not None

    def announce(self, epoch: int, now_ns: int) -> Announce:
        """The peer role's ``SessionStart`` of this session with ``epoch``."""
        if self.epoch is None:
            self._bind(epoch, now_ns)
            return Announce.BOUND
        if epoch == self.epoch:
            self.last_seen_ns = now_ns
            return Announce.REFRESHED
        last = self.last_seen_ns
        if last is not None and now_ns - last >= self.timeout_ns:
            self._bind(epoch, now_ns)
            self.takeovers += 1
            return Announce.TAKEOVER
        self.rejected += 1
        return Announce.REJECTED

    def leave(self, epoch: int) -> bool:
        """The peer role's ``SessionStop`` with ``epoch``: True if it was the bound one (the
        binding is released); a stop from any other epoch changes nothing."""
        if self.epoch is None or epoch != self.epoch:
            return False
        self.epoch = self.tag = self.last_seen_ns = None
        return True

    def accepts(self, tag: int) -> bool:
        """Whether a kinematic sample with ``tag`` comes from the bound peer."""
        return self.tag is not None and tag == self.tag

    def admit(
        self, payload: Any, decode: Callable[[Any], S], counters: MutableMapping[str, int]
    ) -> S | None:
        """The first two steps of each daemon's kinematic drain, per sample: decode it
        (malformed: counted ``malformed_dropped``, dropped) and keep it only if it carries
        the bound peer's tag (another session's, a second or forged peer's: ``foreign_dropped``;
        any before a peer has announced itself: ``unbound_dropped``). None: dropped."""
        s = drop_malformed(decode, payload, counters)
        if s is None:
            return None
        if not self.accepts(s.session_tag):
            counters["foreign_dropped" if self.bound else "unbound_dropped"] += 1
            return None
        return s

    def seen(self, now_ns: int) -> None:
        """A sample of the bound peer arrived: it is alive."""
        self.last_seen_ns = now_ns

    def _bind(self, epoch: int, now_ns: int) -> None:
        self.epoch = epoch
        self.tag = instance_tag(self.session, epoch)
        self.last_seen_ns = now_ns
