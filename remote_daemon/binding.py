"""One operator per session: the remote follows the operator that opened the session.

Every operator instance announces itself with ``SessionStart(session, "operator", epoch)``
(at start and every second after, so a remote that starts later still learns it), and every
kinematic sample it sends carries :func:`shared.keys.operator_tag` of its session and epoch.
The remote binds to the first operator it hears and from then on accepts only samples with
that operator's tag:

- a ``SessionStart`` from another epoch while the bound operator is alive (a sample or an
  announcement of it within ``timeout_ns``) is **rejected**: counted, reported in the remote's
  status (``operators_rejected``, and the bound tag so the rejected operator can tell), its
  samples dropped;
- the bound operator leaves explicitly with ``SessionStop(..., epoch)`` (a hand-over: the next
  operator to announce itself binds); the robot holds while no operator is bound;
- a bound operator silent for ``timeout_ns`` (crashed, its machine gone) may be replaced by
  the next announcement (**takeover**); the robot has been holding on its watchdog since the
  silence began, and the new operator's samples start from the held pose.

This is an integrity rule among authenticated peers, not authentication: without the TLS and
access control of ``docs/security.md`` a peer on the network can copy a tag it observed. The
tag is 16 bits (the kinematic wire format's field): two operator instances of one session
collide with probability 1/65 536, in which case the second one's samples are not told apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from shared.keys import operator_tag


class Announce(Enum):
    """What an operator's ``SessionStart`` did to the binding."""

    BOUND = "bound"  # no operator was bound: this one now is
    REFRESHED = "refreshed"  # the bound operator announced itself again
    REJECTED = "rejected"  # another operator is bound and alive
    TAKEOVER = "takeover"  # the bound operator had gone silent: this one replaces it


@dataclass
class OperatorBinding:
    """The remote's binding to one operator instance (pure: times in, decisions out)."""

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
        """An operator's ``SessionStart`` of this session with ``epoch``."""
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
        """An operator's ``SessionStop`` with ``epoch``: True if it was the bound one (the
        binding is released); a stop from any other epoch changes nothing."""
        if self.epoch is None or epoch != self.epoch:
            return False
        self.epoch = self.tag = self.last_seen_ns = None
        return True

    def accepts(self, tag: int) -> bool:
        """Whether a kinematic sample with ``tag`` comes from the bound operator."""
        return self.tag is not None and tag == self.tag

    def seen(self, now_ns: int) -> None:
        """A sample of the bound operator arrived: it is alive."""
        self.last_seen_ns = now_ns

    def _bind(self, epoch: int, now_ns: int) -> None:
        self.epoch = epoch
        self.tag = operator_tag(self.session, epoch)
        self.last_seen_ns = now_ns
