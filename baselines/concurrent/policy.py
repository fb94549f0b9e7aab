"""The concurrent controller: a coordinator that runs one phase unit per step."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.geometry import sense_sphere_directions

from ...policies.base import Policy, make_actions, stack_observations
from ...policies.phases import Phase, PhaseUnit
from .._common import agent_slots, check_number
from .claims import Claims
from .gather import Gather, Start
from .state import Plan, Ranges, ShapeView, Step
from .travel import Travel

__all__ = ["ConcurrentPolicy", "Form", "SELECTIONS"]

SELECTIONS = ("bfs", "gain")


class Form:
    """Phase :attr:`Phase.FORM`: plan whenever the plan is stale, then move every mover.

    The leader switches its sensor on (Algorithm 1, line 3). A planning round
    (:class:`~baselines.concurrent.claims.Claims`) runs whenever the deployed or
    pending ARs changed and idle ARs are left; then every mover travels
    (:class:`~baselines.concurrent.travel.Travel`) and the cut-off ones recover.

    Parameters
    ----------
    plan : Plan
        The shared plan of placements.
    claims : Claims
        Runs the planning rounds.
    travel : Travel
        Moves the movers and lands them.
    """

    def __init__(self, plan: Plan, claims: Claims, travel: Travel):
        self.plan, self.claims, self.travel = plan, claims, travel
        self._plan_key: tuple[bytes, bytes] | None = None
        self._stalled = 0  # steps with a frontierPt left and no AR pending

    def step(self, step: Step) -> Phase:
        """One step of the formation."""
        plan, lead = self.plan, step.lead
        if not step.sensing[lead]:
            step.sensor[lead] = 1.0
        node = plan.node_positions(step.slots, step.pos)
        idle = step.ok & ~step.sensing & ~plan.pending[step.slots]
        idle[lead] = False
        self._stalled = self._stalled + 1 if np.any(idle) and not np.any(plan.pending) and np.any(
            step.obs["frontier_mask"][step.deployed_rows()] > 0.5) else 0
        if self._stalled > self.travel.ranges.patience:
            plan.release_landed()
            self._plan_key = None
            self._stalled = 0
        # Plan again only when the deployed or pending ARs changed (or a stall was found).
        if step.sensing[lead] and np.any(idle) and plan.key() != self._plan_key:
            self.claims.claim(step, node)
            node = plan.node_positions(step.slots, step.pos)
            self._plan_key = plan.key()
        self.travel.step(step, node)
        self.travel.recover(step)
        return Phase.FORM


class ConcurrentPolicy(Policy):
    """Claim every free frontierPt at once and send idle ARs there together.

    Parameters
    ----------
    arrive_tol : float, optional
        A mover may switch its sensor on once within this distance (metres) of
        its target; > 0. Default ``max(1.5 N, 0.01 r_sc)`` (N: process-noise
        strength).
    place_margin : float, optional
        Targets sit at ``r_place = r_sc - place_margin`` from their holder;
        in (arrive_tol, r_sc / 2). Default ``arrive_tol + 4.5 N``, so a mover,
        at most ``r_place + arrive_tol`` from its anchor, is 4.5 noise standard
        deviations inside the link range; with sensing noise (``sense_noise``
        s, ``sense_noise_bearing`` b) plus ``3 (s + r_sc b)``, at most
        that part capped at ``0.45 r_sc`` in all. The trains' ``r_follow``
        shrinks by the same amount (down to ``r_sc / 2``).
    claim_radius : float, optional
        A frontierPt within this distance of a pending target counts as
        covered by it; in (0, r_sc]. Default ``r_sc``.
    selection : {"bfs", "gain"}
        Which offered frontierPt is claimed next: of the holder fewest hops
        from the leader, most uncovered volume first (Algorithm 1's order), or
        the most uncovered volume overall.
    gain_samples : int
        Size of the leader's quasi-random sample of the shape; >= 64.
    rendezvous : bool or None
        Gather at the leader first (Section 4.2). None: only if the leader's
        senseSphere holds no shapePt.
    leader_speed : float
        Speed (fraction of S_1) at which the leader creeps towards the shape
        when its senseSphere holds no shapePt; in (0, 1].
    widen : float
        The arrival tolerance grows by ``arrive_tol / 10`` per step spent near
        the target, up to ``widen * arrive_tol``; >= 1.
    patience : int
        Steps near the target after which any landing within the tolerance is
        accepted; >= 0.

    Attributes
    ----------
    phase : Phase
        :attr:`Phase.START`, ``RENDEZVOUS`` or ``FORM``.
    n_claims : int
        ARs sent to a frontierPt so far.
    """

    name = "concurrent"

    def __init__(self, arrive_tol: float | None = None, place_margin: float | None = None,
                 claim_radius: float | None = None, selection: str = "bfs",
                 gain_samples: int = 4096, rendezvous: bool | None = None,
                 leader_speed: float = 0.5, widen: float = 2.0, patience: int = 30):
        self.arrive_tol = None if arrive_tol is None else check_number(
            "arrive_tol", arrive_tol, 0.0, lo_strict=True)
        self.place_margin = None if place_margin is None else check_number(
            "place_margin", place_margin, 0.0, lo_strict=True)
        self.claim_radius = None if claim_radius is None else check_number(
            "claim_radius", claim_radius, 0.0, lo_strict=True)
        if selection not in SELECTIONS:
            raise ValueError(f"selection={selection!r} is invalid: allowed {SELECTIONS}")
        self.selection = selection
        self.gain_samples = check_number("gain_samples", gain_samples, 64, integer=True)
        if rendezvous is not None and not isinstance(rendezvous, (bool, np.bool_)):
            raise ValueError(f"rendezvous={rendezvous!r} is invalid: allowed True, False or None")
        self.rendezvous = rendezvous
        self.leader_speed = check_number("leader_speed", leader_speed, 0.0, 1.0, lo_strict=True)
        self.widen = check_number("widen", widen, 1.0)
        self.patience = check_number("patience", patience, 0, integer=True)

    def reset(self, env: Any, seed: int | None = None) -> None:
        """Start an episode on ``env`` (already reset): derive the ranges, start an empty plan."""
        super().reset(env, seed)
        if env.config.obstacles:
            raise ValueError("ConcurrentPolicy does not support obstacles (a straight leg could be "
                             "blocked); use the paper policy")
        self.ranges = rg = self._ranges(env.config)
        self.plan = Plan.empty(rg.n_slots)
        shape = ShapeView(self.env, rg, self.gain_samples)
        form = Form(self.plan, Claims(rg, self.plan, shape), Travel(rg, self.plan, shape))
        gather = Gather(rg, shape, form)
        self.units: dict[Phase, PhaseUnit[Step]] = {
            Phase.START: Start(shape, self.rendezvous, gather, form),
            Phase.RENDEZVOUS: gather,
            Phase.FORM: form,
        }
        self.phase = Phase.START

    def _ranges(self, cfg: Any) -> Ranges:
        """The episode's :class:`Ranges`: the given margins, or their defaults for ``cfg``."""
        r = cfg.r_sc
        tol = max(1.5 * cfg.noise, 0.01 * r) if self.arrive_tol is None else self.arrive_tol
        # Sensing error (A1 relaxed): the measured vectors that localise an AR are off
        # by about sense_noise in range and r_sc * sense_noise_bearing sideways;
        # every link margin grows by 3 times that (0 with exact sensing).
        sense = 3.0 * (cfg.sense_noise + r * cfg.sense_noise_bearing)
        base = tol + 4.5 * cfg.noise
        # (The sensing part is capped so that the margin stays below r_sc / 2.)
        margin = base + min(sense, max(0.45 * r - base, 0.0)) if self.place_margin is None \
            else self.place_margin
        if not tol < margin < 0.5 * r:
            raise ValueError(f"place_margin={margin!r} is invalid: allowed > arrive_tol ({tol:g}) "
                             f"and < r_sc / 2 ({0.5 * r:g})")
        claim = r if self.claim_radius is None else self.claim_radius
        if claim > r:
            raise ValueError(f"claim_radius={claim!r} is invalid: allowed > 0 and <= r_sc ({r:g})")
        r_place = r - margin
        r_link = r_place + tol
        follow = r - 4.5 * np.sqrt(2.0) * cfg.noise - 0.5
        return Ranges(r=r, dt=cfg.dt, tol=tol, r_place=r_place, r_claim=claim, r_link=r_link,
                      r_route=2.0 * (r_place - tol), r_hold=0.5 * (r_link + r),
                      r_follow=follow - min(sense, max(follow - 0.5 * r, 0.0)),
                      eps=cfg.rendezvous_eps, eps_stop=0.75 * cfg.rendezvous_eps,
                      dirs=sense_sphere_directions(cfg.sense_grid), n_slots=cfg.n_slots,
                      selection=self.selection, leader_speed=self.leader_speed, widen=self.widen,
                      patience=self.patience)

    @property
    def n_claims(self) -> int:
        """ARs sent to a frontierPt so far."""
        return self.plan.n_claims

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Actions of every AR for one step."""
        agents, obs = stack_observations(observations)
        if not agents:
            return {}
        slots = agent_slots(agents)
        step = Step.observe(obs, slots, self.ranges.dt)
        if step is None:
            return make_actions(agents, np.zeros((len(agents), 3)), np.zeros(len(agents)))
        plan = self.plan
        present = np.zeros(self.ranges.n_slots, dtype=bool)
        present[slots] = True
        plan.forget_lost(present)
        plan.deployed[:] = False
        plan.deployed[slots[step.sensing & step.ok]] = True
        plan.pending &= ~plan.deployed
        self.phase = self.units[self.phase].step(step)
        norm = np.linalg.norm(step.velocity, axis=1, keepdims=True)
        velocity = np.where(norm > 1.0, step.velocity / np.maximum(norm, 1e-12), step.velocity)
        return make_actions(agents, velocity, step.sensor)
