"""The paper's controller (Kim 2022, Sections 4-6) as the project's reference policy.

:class:`PaperPolicy` runs, through ``env.step`` only:

1. **Distributed rendezvous** (Section 4.2, Algorithm 2 of the paper's ref. [9]).
   A spanning tree T rooted at the leader is built from the BFS of Section 4.1;
   every AR memorises its ancestors. A leaf visits its ancestors in turn with
   Eq. (8); an AR that has met all its descendants starts doing the same; it
   stops when it is within ``rendezvous_tol`` of the leader, so that Eq. (7)
   (every AR within ``rendezvous_eps`` of the leader) holds at the end.
2. **Leader approach** (Section 4.2, last part): while no senseSphere point of
   the leader lies in the shape (and the leader is not inside it), the leader
   moves slowly towards the shape and the others follow it; then they settle
   on it again.
3. **Algorithm 1**: the leader switches its sensor on first; then the resting ARs
   ``u_N -> u_2`` are sent one at a time. Each finds the frontierPt holder
   ``u_f`` at the smallest hop distance, tracks the tree path to it with Eq. (8),
   then the edge to the chosen frontierPt of ``u_f``, and switches its sensor on
   (EnableSensor, Algorithm 2) on arrival. It stops when no AR reports a
   frontierPt holder within reach, or no resting AR is left.
4. **Algorithm 3** (Section 5): when frontierPts reappear after failures, or new
   ARs are added, the spare ARs rendezvous at the leader (which stays still) and
   Algorithm 1's loop covers the holes with them.
5. **Shape change** (Section 6.1.2): when the leader's shape changes, every AR
   switches its sensor off, all rendezvous at the still leader, then Algorithm 1
   runs on the new shape.
6. **Flocking** (Sections 1, 6.1): once formed, :meth:`PaperPolicy.start_flocking`
   (or ``flock_velocity``) makes the leader broadcast its velocity with message
   ``1`` (> 0.5 means *flock*); every AR applies it (A4) and corrects its own
   noise drift towards its place in the formation: its offset from the leader
   when the flock started, measured through the formation tree (each AR's
   ``u_f``), carried along the leader's reference track.

Information used, and the assumption that grants it
---------------------------------------------------
* ``close_rel``, ``close_id``, ``close_flags[:, 0]`` (neighbour), ``close_hops[:, 0]``:
  relative coordinates, ids and BFS hop counts of an AR's closeARs -- A1, plus
  the hop-count messages of the distributed BFS (Section 4.1, Eq. 6).
* ``parents_rel`` / ``parents_id``: the AR's BFS parents (towards the leader and
  towards the nearest frontierPt holder) and the measured vector to them -- the
  BFS messages of Section 4.1 and A1. At a rendezvous start every AR memorises
  its parent in T and the measured vector to it; the ancestors' ids and those
  vectors travel up and down T as messages.
* ``self[0]`` / ``self[1]`` (hop counts to the leader / the nearest frontierPt
  holder): the distributed BFS; ``self[2]`` own sensor state; ``self[4]`` own S_i.
  ``self[1] == 0`` marks a frontierPt holder; "no frontierPt detected" is "no
  holder that the leader's BFS reaches".
* ``frontier_rel`` / ``frontier_mask`` of ``u_f``: its own frontierPts -- A2,
  sent to ``u_i`` over the path (and the choice of ``f_{u_i}`` made there).
* ``global_pos`` of the leader and ``env.shape`` -- A4 (only the leader uses them:
  to anchor the swarm's frame, to test its own senseSphere points for shapePts,
  to approach the shape, and to notice that the user gave a new shape by the
  identity of ``env.shape``).
* Global positions: a deployed AR localises itself on arrival from ``u_f``'s
  (or the leader's) global position and its measured vector (Theorem 2); at a
  rendezvous start the still ARs' positions are composed from the measured tree
  edges down from the leader. The leader can send these to any AR (A4).
* The leader's broadcast (A4) carries the coordinator state: whose turn it is in
  Algorithm 1 / 3 (the token ``u_i`` of "i = i - 1", handed down by id), the
  rendezvous-complete signal (Eq. 7 holds), the shape-change order (switch
  sensors off and rendezvous), and the flocking velocity. Those live in this
  object, which plays the leader's and the ARs' memories; each AR's motion uses
  only its own observation plus what the messages above carry.
* ``env.config`` public parameters (``r_sc``, ``dt``, ``noise`` to size margins,
  ``max_speed``, ``rendezvous_eps``, ``sense_grid``, ``n_slots``) and the agent
  names (``env.possible_agents``; ``env.agents`` only to drop dead agents from a
  plain observation dict).

It never reads ``env.world``, ``env.network``, ``env.frontier`` or ``env.coverage``
(``tests/test_paper_policy.py`` runs it behind a view of the env without them).

Navigation. A moving AR steers by Eq. (8) towards the relative position of its
current waypoint. That vector is measured directly when the waypoint is listed
among its closeARs or is a BFS parent; otherwise it is the sum of the measured
vector to another localised AR and the two ARs' known positions, which is the
same vector composed from local measurements. When nothing localised is in
sight for a step, the AR dead-reckons with its own last command.

Deviations from the paper (all to survive 1 m process noise, Eq. 10)
--------------------------------------------------------------------
* **Placement margin**: the paper puts ``u_i`` on the frontierPt, at exactly
  ``r_sc`` from ``u_f``; neighbours need a distance strictly below ``r_sc``, so
  with noise that disconnects about half the time. ``u_i`` is placed on the
  segment from ``u_f`` to the frontierPt, ``margin`` metres inside ``r_sc``
  (default ``max(8 sigma, 2 arrive_tol, 0.02 r_sc)``, 8 m for the paper's 1 m
  noise); the frontierPt is then within ``margin`` of ``u_i`` and vanishes as
  in the paper. Why 8 sigma: with S_i dt = 1 m of correction per step against
  1.6 m of noise, an AR hovers around its target with a distance distribution
  ~ r^2 exp(-2 r S_i dt / sigma^2) (mean 1.5 m, tail ~1e-5 beyond 8 m, by that
  estimate). With a 4 m margin and 1.5 m tolerance, one 20-episode run of the
  four paper scenarios had a disconnected step on paper-sphere and on paper-box
  (an AR hovering at its target strayed 4.7 m out), a second run none; with 8 m
  none of the 30 acceptance episodes (seeds 0-4 of the four paper scenarios,
  failures and shape-change) did. 4 m needs fewer ARs on the spheres (38.4 /
  14.0 against 41.8 / 15.2) but more on the boxes (11.4 / 22.8 against 8.8 /
  19.2), and longer times (more retries at the target).
* **Closed-loop final approach**: the last steps use speed ``min(S_i, d / dt)``
  and the AR switches its sensor on only when its estimated position is within
  ``arrive_tol`` of the target and strictly inside ``r_sc - margin / 4`` of
  ``u_f`` (retrying otherwise); an AR at rest commands zero velocity, so no
  process noise acts on it.
* **Look-ahead** (``lookahead=True``, default): instead of touching every AR
  of its path, an AR takes as anchor the furthest path AR already within
  ``r_safe = r_sc - safe_margin`` of it (default ``safe_margin = S_i dt + 3
  sigma``) and heads for the next element of the path (AR, or ``f_{u_i}``
  after ``u_f``) when that lies within ``r_safe`` of the anchor too -- the
  anchor's ``r_safe`` ball is convex, so the straight leg stays inside it --
  and for the anchor itself otherwise. It is thus always within ``r_safe`` of a
  still AR; paths and times are shorter (measured below). ``lookahead=False``
  visits every AR of the path within ``waypoint_tol``, as the paper words it.
* **Tree parents** (``tree_parent="nearest"``): among the neighbours one hop
  closer to the leader, the nearest is taken as parent in T (the BFS leaves this
  tie open), so edges are short and an AR that starts to move is rarely near the
  edge of its parent's range.
* **Partitions after failures** (not in the paper): failures can cut deployed
  ARs off the leader's network (their BFS hop count becomes -1). Such an AR,
  once it sees a connected closeAR (A1), switches its sensor off, moves to it,
  rendezvouses at the leader and becomes a spare; Algorithm 3 covers its post.
* **Flocking under noise**: with 1 m noise per step against S_i dt = 1 m of
  correction, drift cannot be cancelled every step; the flock pauses whenever a
  formation edge reaches ``r_sc - (S_i dt + 2 sigma)``: the leader stands still
  and, top-down, only the ARs whose edge is (or would become) stretched move
  back next to their parent, the others command zero velocity. It resumes when
  every edge is back within ``max(r_sc - 2 (S_i dt + 2 sigma), start + sigma)``.
  Connection is kept; the mean speed is below the commanded one (measured on
  small-sphere, 0.27 m/s commanded: about 0.18 m/s at 0.5 m noise, 0.14 at 1 m).
* **Leader approach**: the leader heads for the nearest of 2048 quasi-random
  interior points of the shape at ``leader_speed * S_1``; the resting ARs
  follow it and settle within ``rendezvous_tol`` when it stops.

Open choices (constructor parameters): ``point_choice`` (which frontierPt of
``u_f``), ``holder_choice`` (ties between holders at the same hop distance),
``arrive_tol``, ``margin``, ``safe_margin``, ``waypoint_tol``,
``rendezvous_tol``, ``leader_speed``.

Layout: one module per phase, each beside the paper's text -- ``rendezvous``
(Section 4.2), ``approach`` (Section 4.2, last part), ``algorithm1``
(Algorithm 1), ``algorithm3`` (Algorithm 3 and the shape change of Section
6.1.2), ``flocking`` (Section 6.1), ``rejoin`` (partitions, not in the paper);
``state`` holds what they share (the :class:`Settings`, the ARs'
:class:`Memory`, the per-step :class:`Step`) and ``policy`` the coordinator,
which maps the current :class:`~policies.phases.Phase` to its unit.
"""

from ..phases import Phase
from .policy import HOLDER_CHOICES, POINT_CHOICES, TREE_PARENTS, PaperPolicy
from .state import LEADER, Memory, Role, Settings, Step

__all__ = ["PaperPolicy", "Phase", "Role", "Settings", "Memory", "Step", "LEADER", "POINT_CHOICES",
           "HOLDER_CHOICES", "TREE_PARENTS"]
