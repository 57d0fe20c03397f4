"""How many messages a robot may send: a token bucket per robot, shared by its connections to one API process.

A robot may send ``rate_per_s`` messages a second on average and ``burst`` at once (frames, telemetry, pings and
command acks alike; its hello is not counted). A message over the limit is dropped before it is parsed, and
the robot's next message is read only once the rate allows one: the socket is not read meanwhile, so TCP slows
a flooding robot down to its rate and it costs the server what a robot at that rate costs, and the other
robots' frames go on. The robot hears a ``rate-limited`` error at most once a second, with how many were
dropped since the last one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

NOTICE_EVERY_S = 1.0


@dataclass
class TokenBucket:
    rate_per_s: float
    burst: int
    tokens: float = field(init=False)
    refilled_at: float = 0.0
    dropped: int = 0  # since the last notice
    noticed_at: float = float("-inf")

    def __post_init__(self) -> None:
        self.tokens = float(self.burst)

    def admit(self, now_s: float) -> bool:
        """Whether a message arriving at ``now_s`` (monotonic seconds) may be handled; counts it if dropped."""
        self.tokens = min(float(self.burst), self.tokens + (now_s - self.refilled_at) * self.rate_per_s)
        self.refilled_at = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        self.dropped += 1
        return False

    def wait_s(self) -> float:
        """How long until the next message may be admitted (0 when one may be now)."""
        return max(0.0, (1.0 - self.tokens) / self.rate_per_s)

    def notice(self, now_s: float) -> int | None:
        """How many messages were dropped since the robot was last told, when it is time to tell it again."""
        if now_s - self.noticed_at < NOTICE_EVERY_S:
            return None
        dropped, self.dropped, self.noticed_at = self.dropped, 0, now_s
        return dropped


@dataclass
class RobotRateLimits:
    """The buckets of every robot streaming to this API process."""

    rate_per_s: float
    burst: int
    buckets: dict[int, TokenBucket] = field(default_factory=dict)

    def bucket(self, robot_id: int) -> TokenBucket:
        if robot_id not in self.buckets:
            self.buckets[robot_id] = TokenBucket(self.rate_per_s, self.burst)
        return self.buckets[robot_id]
