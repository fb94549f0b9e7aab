"""Many ARs at once: the paper's guarantees with concurrent moves.

Kim's Algorithm 1 moves one AR at a time: u_i leaves only after u_{i+1} has
switched its sensor on, so the time to cover the shape is the *sum* of the
movers' trips. This controller keeps what makes that algorithm safe -- a
connected network at every step, one leader with global coordinates, coverage
certified by the absence of frontierPts (Theorem 1), local measurements only --
but every AR that has a job travels at once, so the time is about the
*longest* single trip.

The stationary backbone
-----------------------
The paper first gathers every AR at the leader (Section 4.2) so that a mover
leaving disconnects nobody. Here that role is played by the *backbone*: every
AR that stands still -- the deployed ARs (sensor on, they hold station) and
the idle ARs not given a job. Standing ARs feel no process noise (Eq. 10 acts
on maneuvering ARs), so the links between them never change. Two rules keep
the network connected at every step:

* an idle AR becomes a mover only if the backbone stays connected without it
  (it is not an articulation point of the backbone's neighbour graph, jointly
  for a batch) and every mover keeps a backbone AR within ``r_link``;
* a mover stays within ``r_link = r_place + arrive_tol`` of a backbone AR, its
  *anchor* (or follows its holder, see Trains below), so it is that AR's
  neighbour with ``r_sc - r_link`` (4.5 noise standard deviations by default)
  to spare. It travels by straight legs inside
  its anchor's ball: a segment stays within ``max(|x - a|, |y - a|)`` of any
  point ``a``, so a leg between two points of a ball never leaves it.

A mover's *goal* is its target once a backbone AR is within ``r_link`` of it
(the target's holder once deployed, or an idle AR nearby); until then it is
the point nearest the target of the ball ``B(b, r_place - arrive_tol)`` of the
backbone AR ``b`` nearest the target, where the mover waits. The backbone ARs
within ``r_link`` of the goal are its *ends*. The mover's anchor is the backbone
AR within reach with the shortest route (through backbone ARs at most
``2 (r_place - arrive_tol)`` apart) to an end; from an end it flies straight to
the goal, otherwise to the point of ``B(anchor, r_place) ∩ B(next,
r_place - arrive_tol)`` nearest its target (``next``: the following AR on the
route), where ``next`` becomes its anchor. Legs are therefore nearly straight.

Trains. A mover whose target hangs from a still-pending holder need not wait:
it may follow that holder, heading for the point nearest its target within
``r_follow = r_sc - 4.5 sqrt(2) N`` of the holder's commanded next position
(both ends of that link feel noise), as long as the step ends there or within
``r_link`` of a backbone AR. A chain of placements then travels as one train
-- each link kept, the tail anchored to the backbone -- and the last AR of a
chain arrives about when a straight flight would bring it. A follower beyond
``r_hold`` of the backbone hangs on its holder's link alone: the holder brakes
when its step would stretch that link, and the follower closes in on it
rather than turn back (without that, on shapes the leader starts outside of,
a holder that turned or a follower routed back cut the follower off).

By default (``rendezvous=None``) the ARs start from where Eq. (9) deployed
them if the leader's senseSphere already holds a shapePt; otherwise, or with
``rendezvous=True``, they first rendezvous at the leader (Section 4.2, all at
once: straight at full speed, stopping within ``0.75 epsilon``; equal-speed
motion towards a common point never lengthens a link) while the leader creeps
towards the shape. Eq. (7) then holds at one instant and from there on only
movers move. Without the rendezvous the idle ARs never move at all, so the
ARs that maneuver are exactly the ones sent to a frontierPt.

Claims: the plan of placements
------------------------------
As in Algorithm 1, an AR is sent to a frontierPt of a deployed AR, at
``r_place = r_sc - place_margin`` from it along the frontierPt's direction.
All the free frontierPts are claimed in one planning round: a claim creates a
*pending* AR at its target; frontierPts within ``claim_radius`` of a pending
target are no longer offered (they will be covered), and the pending AR's own
future frontierPts -- points of its senseSphere inside the shape that nobody
covers or will cover -- are offered at once. One round thus lays out the tree
of placements that Algorithm 1 builds one arrival at a time. Which offered
frontierPt is claimed next: as in Algorithm 1, one of the holder fewest hops
from the leader (``selection="bfs"``, default), the one whose ball covers the
most uncovered shape volume first (volume on a fixed quasi-random sample of
the shape); or the most volume regardless of hops (``"gain"``). The claims of
a round go to idle ARs by a min-cost assignment on the fourth power of the
straight-line distance (close to minimising the longest trip). A round runs
whenever the deployed or pending ARs changed and idle ARs are left.

Landing. At its target a mover switches its sensor on (Algorithm 2) once it
is within ``arrive_tol`` -- widening, up to ``widen`` times, with every step
spent near the target, because the last metres are a random walk (a 1 m step
against 1 m of noise per axis). A landing off the exact target could uncover
a point the plan counted as covered by it and reveal a frontierPt only after
it lands, far from the idle ARs, so a landing is accepted only if every point
entrusted to the AR is still covered and its own frontierPts are those it
would have had at the target (``Travel._landing_ok`` in ``travel``); the last
steps aim at the point near the target with the most slack for the entrusted
points. After ``patience`` steps near the target any landing is accepted.

What an AR knows, and from which assumption
-------------------------------------------
* Positions: every AR connected to the leader is localised by chaining the
  relative vectors of the spanning tree T from the leader (Theorem 2's
  deduction; :func:`baselines._common.localise`). Steering by the difference
  of two localised positions is steering by the relative vector to a closeAR
  (A1); the env's closeAR list is cut at ``k_close`` entries, chaining gives
  the same vector for any AR. A mover cut off from the leader (a rare case)
  closes in on its nearest sensing closeAR, measured directly.
* frontierPts of deployed ARs (A2, ``frontier_mask``) and every AR's sensor
  state (``self``).
* The shape: localised ARs test points of their own future senseSphere
  (Section 3.1: the leader sends the shape); the leader's coverage-volume
  sample (A4).
* Claims, the backbone graph, its articulation points and shortest routes:
  one broadcast per claim, like the frontierPt "disappearance" broadcast of
  Section 4.3 (the leader also reaches every AR directly, A4); articulation
  points and shortest paths have distributed algorithms on the same one-hop
  links. The policy object plays all the ARs' memories.
* ``env.config``: r_sc, epsilon, dt, the process-noise strength, sense_grid.

Not supported: obstacles (a straight leg could be blocked); ``reset`` raises.
Failures are survived (claims of lost ARs are dropped and re-made) but not
tuned for.

Layout: ``gather`` (the start and Section 4.2's rendezvous), ``claims`` (the
plan of placements), ``travel`` (the backbone, trains, landing), ``state``
(what they share: the :class:`Ranges`, the :class:`Plan`, the per-step
:class:`Step`) and ``policy`` (the coordinator, which maps the current
:class:`~policies.phases.Phase` to its unit, as :mod:`policies.paper` does).
"""

from ...policies.phases import Phase
from .policy import SELECTIONS, ConcurrentPolicy
from .state import Plan, Ranges, Step

__all__ = ["ConcurrentPolicy", "Phase", "Plan", "Ranges", "Step", "SELECTIONS"]
