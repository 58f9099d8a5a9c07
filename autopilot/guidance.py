"""Guidance for the operator's modes: paths the boat can fly, and a virtual target on them
that waits for the boat (the manoeuvring problem), tracked by the trajectory-tracking law.

**Paths** (``Path``), parameterised by arc length s (so |p'(s)| = 1): straight legs between
waypoints joined by turns tangent to both legs, so the path is C1 (position and tangent
continuous). A corner's turn (``_Turn``) is a symmetric pair of clothoids (Euler spirals):
the curvature rises linearly from 0 to 2 theta / L at mid-turn and falls back to 0, so the
yaw rate the reference asks ramps up and down instead of stepping (measured: a circular
fillet's curvature step kicked the sway-heading coupling of the law at low speed, 0.4 m of
overshoot on a 3 m square; the clothoid pair 0.14 m). Its length L is the longest that

- passes within ``CORNER_SHARE * WP_RADIUS`` of the corner (so the corner is reached), and
- fits its tangent points in half of each leg it shares with another turn (all of the
  first and last legs);

where it would ask more than ``TURN_RATE_RAD_S`` (the boat's turning ability: the law's
clamp of r*) the path slows to ``TURN_RATE_RAD_S / curvature``. A path that starts moving
along a heading (``legs(..., heading)``) begins with a circular turn of radius U /
TURN_RATE_RAD_S (at most half the radius that would reach the first waypoint) from that
heading onto its first leg
(a Dubins circle-straight start), so a boat facing away from its first leg is given a turn
it can fly, not a leg behind it; to the side with the least turning, the first corner after
it counted twice, and ending in a clothoid where that corner turns its way ("The start
turn's side and its exit" below).

The speed along the path ``U_d(s)`` is the legs' speed, the turns' slower one, reached with
at most ``ACCEL_M_S2`` of deceleration before each turn and before the end (where the path
stops), and at most ``ACCEL_M_S2`` of acceleration after (applied to the target, below).

**Virtual target** (``Target``): a point p_d(s) on the path with the path-parameter update
law of the manoeuvring problem (Skjetne, Fossen & Kokotovic, Automatica 2004, the
unit-tangent gradient update law; Fossen, Handbook of Marine Craft Hydrodynamics and Motion
Control, path-following chapter)::

    s' = (U_d(s) - K_S * e_along) / |p_d'(s)|,   e_along = T(s) . (p_d(s) - p),

clamped to ``0 <= s'`` (the target never goes back) and to ``s'_prev - BRAKE_M_S2 dt <= s'
<= s'_prev + ACCEL_M_S2 dt`` (bounded acceleration and deceleration of the reference).
``e_along`` > 0 is how far the target is ahead of the boat ``p`` along the path: a boat that
lags or stands still holds the target at most about U_d / K_S + U_d^2 / (2 BRAKE_M_S2) ahead;
on a bend e_along understates the lead, so farther than that (``Path.leash``) from the boat
the target brakes whatever e_along says. ``Target.update(t, boat)`` advances s once per
control sample (explicit Euler, steps of at most DT_MAX_S), with the boat's (estimated) position;
``Target(t)`` is the reference ``(x_r, y_r, xd, yd, xdd, ydd)`` of ``autopilot.reference``:
p_d(s), p_d' s', p_d' s'' + p_d'' s'^2 at that sample (extrapolated at s' for later t).

**From rest** (``speed`` below REST_M_S) the target starts U_top / K_S along the path (0.4 m at 0.2 m/s):
where the update law, s' = U - K_S e_along = 0, holds it for a boat that stands still, so it
waits there and moves off as the boat does. The law then sees a position error along the
path from the first sample, |alpha| = c U / K_S (about 0.1 m/s), and its heading command
atan2(alpha) - atan2(v, u*) is defined by the path, not by the sway the waves give a boat
at rest (with the target at the boat, |alpha| is as small as v and psi* swings with it).
Measured on 3 m squares from 8 headings (paper, with the preview): mission time at worst 1.33 ->
1.27 x legs/speed, cross-track RMS at worst 0.21 -> 0.14 m. On cs2-hil it helps little: its
first estimates of velocity are off by up to 0.1 m/s, as much as |alpha|.

**Course preview** (``Target(..., preview=tau)``, the vehicle's WP_PREVIEW): the velocity fed
forward, (xd, yd), is the target's speed s' along the path's tangent ``tau`` seconds of travel
ahead of it, T(s + s' tau) s' (the acceleration likewise, at that point); the position is the
target's own. The trajectory-tracking law takes its heading command from that velocity
(psi* = atan2(xd - c x_e, ...), ``autopilot.backstepping`` eq. (12)) and reaches it through two
command filters, the boat's yaw inertia and the sideslip that builds up in a turn, so
without a preview its heading lags the path's course in every turn and the boat swings
wide. Measured on 3 m squares at 0.2 m/s (paper, ``python -m bridge.missions``): cross-track
RMS starting along the first leg 0.080 m without, 0.050 / 0.022 / 0.024 m at tau = 0.3 / 0.6 /
0.9 s (worst of 8 start headings 0.17 / 0.12 / 0.14 / 0.16 m, set by the start); the boat
passes the corners closer, 0.37 / 0.41 / 0.45 / 0.49 m at worst (WP_RADIUS 0.5), and at 1.2 s
it cut them by more than WP_RADIUS. On straight legs it changes nothing.

**Line of sight** (``Target(..., law=c)``, on by default through the vehicle, ``LOS``; not
for LOS-PID, which has its own). The trajectory-tracking law alone takes its heading from
``psi* = atan2(a0) - atan2(v, u*)`` with ``u* = sqrt(|a0|^2 - v^2)``: at 0.2 m/s in these
turns CyberShip II slides outward as fast as it moves ahead (|v| about |a0|), so u* collapses
(the boat crawled through the corners at 0.06 m/s) and psi* swings with the sway, which the
yaw moment itself moves. Path following instead (Breivik & Fossen; integral LOS, Borhaug,
Pavlov & Pettersen): at each sample the target works out the heading and surge it wants,

    psi_d = chi_p - atan((e + sigma e_int) / Delta) - (g beta_f - atan(K kappa_p)),
    u_d = max(sqrt(U^2 - v_f^2), U / 2),  U = s' + LOS_ALONG e_along,

with chi_p and kappa_p the path's course and curvature at the preview point, e the boat's
distance to starboard of the path at the target, e_int its integral (only within 0.1 m of the
path), ``-atan(K kappa)`` the crab angle of a steady turn (K = 0.55 m: v = -K r, measured),
beta_f the measured crab angle atan2(v, u) less that, low-passed (0.1 s) and taken at g = 0.75
(the yaw-made sway closes a loop through it; all of it made the heading wobble on cs2-hil),
v_f the sway low-passed; and hands the law the velocity its guidance turns into exactly
those, ``a0 = u_d (cos, sin)(psi_d) + v (-sin, cos)(psi_d)``, plus the law's position term
c(|z_e|) z_e added back (the position handed is the target's, so the logs keep the tracking
error). The law's eq. (12)-(17) then run unchanged: psi* = psi_d, u* = u_d. The heading error
is followed continuously and psi_d kept within 2.5 rad of the boat's heading, so a start
facing away turns one way. Over the last 0.3 m of a path that ends the velocity blends back
to the path's (the law holds the end point). Measured on 3 m squares from 8 headings
(``python -m bridge.missions``, lockstep): paper RMS along leg 1 / worst 0.022 / 0.14 -> 0.023
/ 0.077 m, within 0.03 m from 2 -> 3 of 8 headings (0.030 m from a fourth), max within 0.15 m
3 -> 7 of 8, time at worst 1.27 -> 1.28x; cs2-hil ``noise-aware-aw`` RMS worst 0.27 -> 0.19 m,
within 0.10 m 4 -> 6 of 8, max within 0.3 m 4 -> 7 of 8 (docs/ground-station.md). Tried and
not kept: the crab filtered at 0.3 / 1 s (worse; 1 s lost the boat on cs2-hil), all of the
measured crab (cs2-hil worst 0.24 m), the crab of the yaw rate modelled instead of the path's
(-K r: lost the track), slower turns (TURN_RATE_RAD_S 0.25 / 0.2 / 0.15 / 0.1), the speed asked
scaled by cos(heading error)^n (n = 1, 2, 4, 8: the boat slides at low speed, time to 1.4-2.2x),
the path's speed lowered off the path, a turn on the spot instead of the start turn (the
yaw-made sway carries the boat 0.4 m sideways, all counted), the start joining the first leg
part way along it (lost the boat from 225 deg on cs2-hil), start turns 0.7-2x as wide, a
longer or shorter lookahead (0.4, 0.7, 0.8 m), a longer preview.

**Low speed: the start turn and the measured crab** (``LOS_START_KAPPA``, ``LOS_START_R_MIN``,
``LOS_CRAB_FULL_SHARE``). The sway a yaw rate makes is about as large as the speed when the
boat turns tighter than about 1.5 m^-1 (the crab of a turn is set by its curvature r / u, not
its speed), and it decays over seconds (little sway damping at low sway speed). From rest the
law turned the boat at up to 0.44 rad/s at 0.03-0.13 m/s (r / u of 3-15 m^-1: from 45 deg on
paper the boat then slid 0.42 m East of the first leg with its heading 45 deg off the course),
and the measured crab angle atan2(v, max(u, 0.05)) of a boat that hardly moves, noise on
cs2-hil (-93 deg from the estimate's first sway at rest), was fed back into the heading asked,
which made more yaw and so more sway. Now, on the start turn (``Path.start_turn``, the arc of
``legs(..., heading)``) the heading asked moves from the boat's own at most LOS_START_R_MIN +
LOS_START_KAPPA u rad/s (0.05 rad/s at rest, 0.65 rad/s at 0.2 m/s, above the law's r* clamp),
so a boat at rest gathers way along its heading first and turns as its speed allows; and the
measured crab's share LOS_CRAB_GAIN is scaled by u / (LOS_CRAB_FULL_SHARE U_top) below 0.7 of
the path's top speed (everywhere: the same loop closes in a slow corner). Measured on 3 m
squares from 8 headings (``python -m bridge.missions``, lockstep), before -> after: paper RMS
worst 0.077 -> 0.042 m (135 deg), within 0.03 m 3 -> 6 of 8 (along leg 1 0.023 -> 0.021 m),
max worst 0.20 -> 0.100 m (8 of 8 within 0.15 m), time at worst 1.28 -> 1.26x; cs2-hil
``noise-aware-aw`` worst 0.194 -> 0.168 m (180 deg), within 0.10 m 6 -> 7 of 8, max 0.44 ->
0.41 m (7 of 8 within 0.3 m), time 1.46 -> 1.37x; cs2-hil ``paper`` worst 0.28 -> 0.17 m,
within 0.10 m 4 -> 6 of 8, max 0.68 -> 0.37 m (5 -> 7 of 8), time 1.55 -> 1.36x. What is left
is 180 deg on cs2-hil: the start turn ends on a diagonal first leg and the first corner (116
deg, a clothoid of peak curvature 2.6 m^-1 to pass within 0.45 m of the corner) is taken at
0.08-0.12 m/s and swung 0.4 m wide. Tried and not kept (lockstep, 8 headings; "worst" is the
worst RMS; the surge share and the crab's speed floor measured with the heading rate bounded in
every turn, the start radius and the join with the crab taken whole from 0.6): the heading rate bounded in every turn, not only the start (LOS_START_KAPPA 3: paper
worst 0.042 m, 6 of 8, but cs2-hil ``noise-aware-aw`` 180 deg 0.25 m and cs2-hil ``paper`` 3 of 8,
0.066 -> 0.114 m along leg 1); in every turn with kappa 2 / 2.5 / 3.5 / 4 m^-1: paper worst 0.157 /
0.090 / 0.059 / 0.062 m; with r_min 0.02 / 0.035 / 0.07 / 0.1 rad/s: 0.084 / 0.062 / 0.056 /
0.057 m; on the start turn only with kappa 1.5 / 2 / 2.5 / 3.5: cs2-hil ``noise-aware-aw`` worst
0.20 / 0.26 / 0.20 / 0.18 m (the boat falls outside the planned start arc); the crab taken whole
from 0.5 / 0.6 / 0.8 / 1.0 of top speed (LOS_CRAB_FULL_SHARE; 0.7 kept): paper worst 0.058 / 0.044
/ 0.053 / 0.072 m, cs2-hil ``noise-aware-aw`` 0.205 / 0.181 / 0.158 / 0.126 m (1.0: paper 4 of 8
within 0.03 m, cs2-hil ``paper`` 225 deg passed its corner at 0.51 m, outside WP_RADIUS); the
measured crab's speed floor 0.05 -> 0.1 m/s instead: paper worst 0.068 m, cs2-hil 0.22 m; the
surge asked at least 0.75 / 1.0 of the ground speed (LOS_SURGE_SHARE 0.5), everywhere: paper worst
0.086 / 0.27 m, or on the start turn only: paper 0.073 / 0.205 m and a corner at 0.56 m on cs2-hil;
start turns 0.8 / 1.25x as wide: paper 135 deg 0.130 / 0.069 m; the start joining the first leg a
half / a third along it when it starts more than 100 deg off it: paper 225 deg 0.136 / 0.076 m,
cs2-hil ``noise-aware-aw`` 225 deg 0.25 / 0.22 m.

**The target waits while the boat faces away** (``WAIT_POWER``, ``WAIT_SHARE``): with
line-of-sight steering U_d(s) in the update law is scaled by max(WAIT_SHARE, cos(err))^WAIT_POWER,
err the heading asked less the boat's (at the last sample): the manoeuvring problem's update
law slowed while the boat turns to its course, so that the target does not run round the next
corner ahead of a boat still turning (the leash and e_along only see position). Measured on top
of the start turn's bound (lockstep, 8 headings): paper worst RMS 0.042 -> 0.041 m (6 of 8;
45 deg 0.030 -> 0.024 m), max 0.100 -> 0.105 m, time at worst 1.26 -> 1.28x; cs2-hil
``noise-aware-aw`` worst 0.168 -> 0.120 m (7 of 8), max 0.41 -> 0.28 m (8 of 8 within 0.3 m),
time at 180 deg 1.37 -> 1.41x; cs2-hil ``paper`` worst 0.171 -> 0.149 m (6 -> 7 of 8), max 0.37
-> 0.32 m, time at 180 deg 1.36 -> 1.49x; guided targets reached 1-1.4 s later. With the cosine
to the first power: paper 90 deg 0.052 m, cs2-hil ``noise-aware-aw`` 90 deg 0.109 m, cs2-hil
``paper`` 90 deg 0.131 m (not kept).

**The start turn's side and its exit** (``START_CORNER_WEIGHT``, ``START_EXIT_RATE``,
``START_EXIT_SHARE``). What was left came from the first corner: from 135 and 180 deg the
start turn went to port (the goal's side; at 180 deg a tie broken by rounding) and ended on a
diagonal first leg, and the first corner, to starboard the square's way, was 116 deg, a
clothoid of peak curvature 2.6 m^-1 to pass within 0.45 m of the waypoint, flown at 0.11 m/s
with the boat crabbing 55-60 deg and swung 0.1 m wide (paper 135 deg: 60 % of the squared
cross-track error, max 0.105 m there; 180 deg 55 %). Now (mission paths with a corner after
the first waypoint) the start turn goes to the side with the least of its sweep plus
START_CORNER_WEIGHT = 2 times that first corner: from 180 deg to starboard (205 deg either
way, the first corner 65 instead of 115 deg), from 135 deg to starboard (244 + 2 x 71 against
161 + 2 x 116; any weight from 1.85 to 6.4 picks the same sides on this square, from 90 deg
it stays to port: 108 + 2 x 108 against 281 + 2 x 79). Measured (lockstep, 8 headings, from
the numbers above): weight 1 (only 180 deg changes): 180 deg paper 0.037 -> 0.024 m, time
1.28 -> 1.16x; cs2-hil ``noise-aware-aw`` 0.120 -> 0.055 m, 1.41 -> 1.17x; cs2-hil ``paper``
0.149 -> 0.067 m, 1.49 -> 1.24x; weight 2 (135 deg too): 135 deg paper 0.041 -> 0.024 m, max
0.105 -> 0.057 m, time 1.20 -> 1.23x; cs2-hil ``noise-aware-aw`` 0.035 -> 0.072 m (1.22 ->
1.27x); cs2-hil ``paper`` 0.073 -> 0.055 m, time 1.27 -> 1.31x. And the start turn's circle
ended at full curvature (1 / R = 1.5 m^-1) onto the line, so the modelled crab and the heading
asked stepped back 40 deg there and the boat swung round it (paper 270 deg: 44 % of the error
in the 73 deg corner after it): where the first corner turns the same way as the start turn
(from 135-315 deg on this square) the circle now ends in a clothoid, its curvature falling to
0 at START_EXIT_RATE = 1 m^-2 (the square's own corners: 1.25 m^-1 over 1.26 m; 1.5 m on the
start circle), over at most START_EXIT_SHARE = half of the turn's sweep, the circle's sweep
solved so that the line from its end points at the waypoint (C2 where the arc was C1).
Measured (lockstep): paper RMS 135 / 180 / 225 / 270 / 315 deg 0.024 / 0.024 / 0.027 / 0.029
/ 0.026 -> 0.018 / 0.018 / 0.018 / 0.019 / 0.027 m; cs2-hil ``noise-aware-aw`` 0.072 / 0.055
/ 0.030 / 0.022 / 0.050 -> 0.032 / 0.020 / 0.022 / 0.022 / 0.039 m; cs2-hil ``paper`` 0.055 /
0.067 / 0.070 / 0.047 / 0.098 -> 0.048 / 0.053 / 0.125 / 0.039 / 0.102 m (225 deg: the
``paper`` law on cs2-hil surges to 0.27 m/s at 0.19 asked into the second corner and swings
0.42 m there, far from the start), time at 135 deg 1.31 -> 1.30x. Guided targets, RTL (one
leg, no corner after it), HOLD and LOITER fly the paths they flew.
Tried and not kept (lockstep): the clothoid exit also where the first corner turns the other
way (from 45 / 90 deg), 0.5 / 1.0 / 1.5 m long: paper 90 deg 0.028 -> 0.043 / 0.067 / 0.072 m
(the boat comes out of the port start into the 108 deg starboard corner and swings 0.15 m wide
in it), though cs2-hil ``noise-aware-aw`` 90 deg 0.088 -> 0.044 / 0.033 m (1.0 / 1.5) and at 1.5
m cs2-hil ``paper`` 90 deg passed its corner at 0.508 m; exits of 1.0 / 1.25 m instead of 1.5:
paper 135-270 deg 0.019-0.020 / 0.0185-0.0187 m, cs2-hil ``paper`` 135 deg time 1.344 / 1.320x;
from 90 deg to starboard (weight 7): paper 0.028 -> 0.019 m but time cs2-hil ``noise-aware-aw``
1.31x, ``paper`` 1.39x; with the starboard start from 135 deg, its circle 0.85 / 1.15x as wide:
paper 0.033 / 0.025 m, cs2-hil ``noise-aware-aw`` 0.105 / 0.066 m, ``paper`` 0.168 / 0.093 m
(1.0: 0.024 / 0.072 / 0.055); the port start from 90 / 45 deg on a circle 0.7x as wide (the
first corner less sharp): paper 0.028 / 0.024 -> 0.044 / 0.066 m, cs2-hil ``noise-aware-aw``
0.088 / 0.022 -> 0.060 / 0.070 m (0.5x: paper 90 deg 0.24 m); the target not waiting on the start turn (WAIT_POWER there 0;
with the side choice, before the exit): paper within 0.03 m from 8 of 8 (worst 0.030 m, 315
deg), cs2-hil ``noise-aware-aw`` worst 0.057 m, ``paper`` 135 deg time 1.31 -> 1.28x but 315 deg
0.098 -> 0.122 m, max 0.32 m (the target runs through the short start turn ahead of the boat);
waiting there by the cosine to the first power: paper 90 / 270 deg 0.045 / 0.035 m, cs2-hil
``paper`` 90 deg 0.138 m; by the cosine squared past a dead band of 0.35 / 0.6 rad: paper 90 deg
0.047 / 0.036 m; for corners sharper than 90 deg a clothoid-arc-clothoid (curvature ramps over
0.35 / 0.25 of the turn each end, peak 2.66 -> 2.18 / 2.05 m^-1 at 116 deg; before the side
choice): paper 135 deg 0.041 / 0.047 m, 90 deg 0.028 -> 0.030 / 0.042 m; a turn's speed
capped also by the rate of its crab angle (TURN_RATE_RAD_S / max(kappa + K kappa' / (1 + K^2
kappa^2)): the square's corners 0.2 -> 0.189 m/s, the 108 deg first corner from 90 deg 0.149
-> 0.119 m/s): paper 90 deg 0.036 m, cs2-hil ``noise-aware-aw`` 0.110 m, ``paper`` 0.117 m (the
others within 0.002 m); the sharp corner faster instead (its speed from 0.75 of its peak
curvature): paper 90 deg 0.029 m, cs2-hil ``noise-aware-aw`` 0.079 m, ``paper`` passed it at 0.506
m; the measured crab's share LOS_CRAB_GAIN 0.75 -> 0.5 (with the side choice, before the
exit): paper within 0.03 m from 3 of 8 (worst 0.044 m, 315 deg), cs2-hil ``noise-aware-aw``
worst 0.095 m, ``paper`` two corners passed at 0.501 / 0.507 m. Not tried: a pivot start
(ArduPilot Rover's WP_PIVOT_ANGLE; the turn on the spot measured above slid 0.4 m sideways:
CyberShip II has no lateral thrust, its yaw moment makes sway).

**Chasing a target beyond its leash** (``CHASE_TURN_SHARE``). Farther than its leash the
target waits and the boat makes for it by pure pursuit. The speed asked then was LOS_ALONG d,
capped at the path's top speed: 0.2 m/s, whose turn at the r* clamp has a radius of
U / TURN_RATE_RAD_S = 0.67 m, about the leash itself (0.65 m). A boat beside its target as far off as that
orbits it at the clamp for ever (a fast host's ground-station test: a mission entered from a
boat holding in GUIDED, the target 0.86 m off, the boat circling it at 0.7 m for 900 s; 2 of 61
timelines of that day drawn in process). Now the speed is also at most the one at which the
circle through the target, curvature 2 sin(eta) / d with eta its bearing off the bow (the
geometry of L1 guidance, Park, Deyst & How 2004), needs CHASE_TURN_SHARE = half of the clamp
(the other half: the outward slide of a turn at low speed): U <= 0.5 * 0.3 d / (2 |sin eta|),
so a boat with its target abeam slows and turns onto it, and one heading for it is not slowed;
a target abaft the beam counts as abeam (|sin eta| = 1: the turn onto it passes abeam; L1
guidance likewise limits eta to 90 deg), or a boat that overshot its target would start its
turn back at full speed, on a circle about as large as the leash.
The squares from rest (paper and cs2-hil, ``python -m bridge.missions``) never chase: their
figures are unchanged bit for bit.
"""
from __future__ import annotations

import math
from typing import Sequence

from autopilot.reference import RefSample

__all__ = ["Path", "Target", "legs", "stop", "loiter", "TURN_RATE_RAD_S", "ACCEL_M_S2", "BRAKE_M_S2", "K_S",
           "CORNER_SHARE"]

TURN_RATE_RAD_S = 0.3  # the most yaw rate a turn asks of the boat: the law's r* clamp (BS_R_STAR_MAX)
ACCEL_M_S2 = 0.04  # the target's speed changes at most this fast: cs2-hil's reverse thrust (1 N on
# m_u = 25.8 kg) with drag gives about 0.06 m/s^2 of braking at 0.44 m/s
BRAKE_M_S2 = 2.0 * ACCEL_M_S2  # ... and slows at most this fast, when it waits for the boat
CORNER_SHARE = 0.9  # a turn passes within this share of WP_RADIUS of its corner
K_S = 0.5  # 1/s: along-path gain of the update law; a still boat holds the target U_d/K_S ahead
REST_M_S = 0.05  # entered slower than this, a target starts from rest: a boat at rest that the waves move, or
# whose first estimates of velocity are off (cs2-hil: 0.03 m/s surge in the first 0.1 s)
DT_MAX_S = 0.1  # s: the longest step s is advanced over
# line-of-sight steering (``Target(..., law=...)``, "Line of sight" above)
LOS = True  # the vehicle steers its paths by line of sight through the backstepping law
LOS_LOOKAHEAD_M = 0.5  # lookahead distance Delta: the course turns atan(e / Delta) towards the path
LOS_INT = 0.2  # sigma of integral LOS: the course turns atan((e + sigma e_int) / Delta)
LOS_INT_BAND_M = 0.1  # m: e_int integrates only this close to the path (not through a start's swing)
LOS_INT_MAX_M = 0.2  # m: |sigma e_int| at most this
LOS_SWAY_K = 0.55  # m: CyberShip II's sway in a steady turn, v = -K r: a crab angle of -atan(K kappa)
LOS_CRAB_S = 0.1  # s: time constant of the low-passed measured crab angle (less the modelled one)
LOS_CRAB_GAIN = 0.75  # share of that remainder subtracted from the heading (less gain round the yaw-sway loop)
LOS_U_MIN_CRAB = 0.05  # m/s: the measured crab angle is atan2(v, max(u, this))
LOS_ALONG = 0.3  # 1/s: the speed over ground asked is the target's plus this times its lead along the path
LOS_SURGE_SHARE = 0.5  # the surge asked, sqrt(U^2 - v^2), is at least this share of that speed U
LOS_MIN_U = 0.01  # m/s: the least speed asked (the law's heading command needs a velocity)
LOS_MAX_ERR = 2.5  # rad: the heading asked is at most this far from the boat's
LOS_CRAB_FULL_SHARE = 0.7  # the measured crab is taken (at LOS_CRAB_GAIN) from this share of the path's top speed
# up, in proportion to the surge below it: slower, it is mostly the sway the yaw rate itself makes
LOS_START_KAPPA = 3.0  # 1/m: on a start turn the heading asked turns at most LOS_START_R_MIN + this * surge
LOS_START_R_MIN = 0.05  # rad/s: ... so a boat at rest gathers way along its heading before it turns
LOS_BLEND_M = 0.3  # m: over the last this much of a path that ends, the law's own tracking takes over
CHASE_TURN_SHARE = 0.5  # chasing a target beyond its leash, the speed asked turns the boat onto the circle
# through it (curvature 2 sin(eta) / d) at this share of TURN_RATE_RAD_S (the rest: the outward slide)
WAIT_POWER = 2  # with line-of-sight steering U_d in the update law is scaled by cos(heading error)^this,
WAIT_SHARE = 0.3  # ... the cosine at least this (the target creeps on while the boat turns to it)
START_EXIT_RATE = 1.0  # 1/m^2: a start turn onto a first corner that turns its way ends in a clothoid, its
# curvature falling at this rate (the square's 90 deg clothoids: 1.25 1/m over 1.26 m) ...
START_EXIT_SHARE = 0.5  # ... over at most this share of its sweep
START_CORNER_WEIGHT = 2.0  # a start turn goes to the side with the least of its sweep + this times the first
# corner after it (a corner sharper than the legs' own is flown slower, its boat sliding wider)
MIN_LEG_M = 1e-6  # shorter legs (repeated waypoints) are merged
_STRAIGHT = 1e-6  # rad: turns smaller than this are none


def _unit(dx: float, dy: float) -> tuple[float, float, float]:
    n = math.hypot(dx, dy)
    return dx / n, dy / n, n


class _Line:
    __slots__ = ("x0", "y0", "tx", "ty", "length")

    def __init__(self, p0, p1):
        self.x0, self.y0 = p0
        self.tx, self.ty, self.length = _unit(p1[0] - p0[0], p1[1] - p0[1])

    def at(self, d: float) -> tuple[float, float, float, float, float]:
        return self.x0 + self.tx * d, self.y0 + self.ty * d, self.tx, self.ty, 0.0

    def distance(self, x: float, y: float) -> float:
        d = min(max((x - self.x0) * self.tx + (y - self.y0) * self.ty, 0.0), self.length)
        return math.hypot(x - self.x0 - self.tx * d, y - self.y0 - self.ty * d)


class _Arc:
    """Circle of radius R about (cx, cy) from angle a0 (from North), turning ``turn`` = +1
    to starboard (heading increasing, angle increasing) or -1 to port, over ``length``."""
    __slots__ = ("cx", "cy", "radius", "a0", "turn", "length")

    def __init__(self, center, radius: float, a0: float, turn: int, sweep: float):
        self.cx, self.cy = center
        self.radius, self.a0, self.turn = radius, a0, turn
        self.length = radius * sweep

    def at(self, d: float) -> tuple[float, float, float, float, float]:
        a = self.a0 + self.turn * d / self.radius
        c, s = math.cos(a), math.sin(a)
        return (self.cx + self.radius * c, self.cy + self.radius * s, -self.turn * s, self.turn * c,
                self.turn / self.radius)

    def distance(self, x: float, y: float) -> float:
        sweep = self.length / self.radius
        rel = (self.turn * (math.atan2(y - self.cy, x - self.cx) - self.a0)) % (2 * math.pi)
        if rel <= sweep:
            return abs(math.hypot(x - self.cx, y - self.cy) - self.radius)
        ends = (self.at(0.0), self.at(self.length))
        return min(math.hypot(x - e[0], y - e[1]) for e in ends)


_GAUSS = ((-math.sqrt(0.6), 5.0 / 9.0), (0.0, 8.0 / 9.0), (math.sqrt(0.6), 5.0 / 9.0))
_CLOTHOID_STEPS = 32


class _Curve:
    """A piece of varying curvature from p0, its heading ``_heading(d)`` and curvature
    ``_curvature(d)`` at arc length d (set by the subclass): position by 3-point Gauss-Legendre
    over _CLOTHOID_STEPS tabulated pieces (exact at the table's knots)."""
    __slots__ = ("x0", "y0", "length", "_knots", "_chords")

    def _tabulate(self, p0, length: float) -> None:
        self.x0, self.y0 = p0
        self.length = length
        self._chords = None
        self._knots = [(0.0, self.x0, self.y0)]
        step = length / _CLOTHOID_STEPS
        for k in range(_CLOTHOID_STEPS):
            d0, x, y = self._knots[-1]
            dx, dy = self._piece(d0, d0 + step)
            self._knots.append((d0 + step, x + dx, y + dy))

    def _piece(self, a: float, b: float) -> tuple[float, float]:
        half, mid = 0.5 * (b - a), 0.5 * (a + b)
        sx = sy = 0.0
        for z, w in _GAUSS:
            h = self._heading(mid + half * z)
            sx += w * math.cos(h)
            sy += w * math.sin(h)
        return half * sx, half * sy

    def at(self, d: float) -> tuple[float, float, float, float, float]:
        k = min(int(d / self.length * _CLOTHOID_STEPS), _CLOTHOID_STEPS - 1)
        d0, x, y = self._knots[k]
        dx, dy = self._piece(d0, d) if d > d0 else (0.0, 0.0)
        h = self._heading(d)
        return x + dx, y + dy, math.cos(h), math.sin(h), self._curvature(d)

    def distance(self, x: float, y: float) -> float:
        """To the nearest of 64 chords (within 3e-4 of the curve for L = 2.5 m, 90 deg)."""
        if self._chords is None:
            pts = [self.at(self.length * k / 64)[:2] for k in range(65)]
            self._chords = [_Line(a, b) for a, b in zip(pts, pts[1:])]
        return min(chord.distance(x, y) for chord in self._chords)


class _Turn(_Curve):
    """Continuous-curvature turn: two clothoids, the curvature rising linearly from 0 to
    2 theta / L at mid-turn and back to 0, turning the heading from h0 by theta over L
    (so the reference's yaw rate ramps instead of stepping)."""
    __slots__ = ("h0", "theta")

    def __init__(self, p0, h0: float, theta: float, length: float):
        self.h0, self.theta = h0, theta
        self._tabulate(p0, length)

    def _heading(self, d: float) -> float:
        f = d / self.length
        return self.h0 + self.theta * (2.0 * f * f if f <= 0.5 else 1.0 - 2.0 * (1.0 - f) ** 2)

    def _curvature(self, d: float) -> float:
        f = d / self.length
        return 4.0 * self.theta / self.length * (f if f <= 0.5 else 1.0 - f)

    @property
    def peak_curvature(self) -> float:
        return 2.0 * abs(self.theta) / self.length


class _Spiral(_Curve):
    """Clothoid piece: the curvature linear from k0 to k1 over ``length``, from p0 along h0
    (the start turn's exit)."""
    __slots__ = ("h0", "k0", "k1")

    def __init__(self, p0, h0: float, k0: float, k1: float, length: float):
        self.h0, self.k0, self.k1 = h0, k0, k1
        self._tabulate(p0, length)

    def _heading(self, d: float) -> float:
        return self.h0 + self.k0 * d + (self.k1 - self.k0) * d * d / (2.0 * self.length)

    def _curvature(self, d: float) -> float:
        return self.k0 + (self.k1 - self.k0) * d / self.length


def _turn_shape(theta: float) -> tuple[float, float]:
    """For a unit-length turn of theta from heading 0 at the origin: the distance from its
    start to the corner (where the legs meet) and from its middle to the corner."""
    t = _Turn((0.0, 0.0), 0.0, theta, 1.0)
    x, y = t.at(1.0)[:2]
    b = x - y * math.cos(theta) / math.sin(theta)
    mx, my = t.at(0.5)[:2]
    return b, math.hypot(mx - b, my)


class Path:
    """Segments (lines and arcs) end to end, each with its speed cap, and the speed ``entry``
    at which each may be entered; ``periodic`` paths (the loiter circle) repeat."""

    def __init__(self, segments: Sequence, speeds: Sequence[float], entry: Sequence[float],
                 point: tuple[float, float], heading: float, periodic: bool = False, start_turn: float = 0.0):
        self.segments = tuple(segments)
        self.start_turn = start_turn  # m: the length of the start turn (``legs(..., heading)``) it begins with
        self.speeds = tuple(speeds)
        self.entry = tuple(entry)
        self.periodic = periodic
        starts, s = [], 0.0
        for seg in self.segments:
            starts.append(s)
            s += seg.length
        self.starts = tuple(starts)
        self.length = s
        self.point = point  # where a path of no length stands
        self.heading = heading
        self.top_speed = max(self.speeds, default=0.0)
        # farther than this from the boat the target brakes: the lead a still boat allows on a line
        self.leash = self.top_speed / K_S + self.top_speed ** 2 / (2.0 * BRAKE_M_S2)

    @property
    def end(self) -> tuple[float, float]:
        return self.at(self.length)[:2] if self.segments else self.point

    def _index(self, s: float) -> tuple[int, float]:
        starts = self.starts
        i = len(starts) - 1
        while i > 0 and s < starts[i]:
            i -= 1
        return i, s - starts[i]

    def at(self, s: float) -> tuple[float, float, float, float, float]:
        """(x, y, T_x, T_y, curvature) at arc length s (clamped to the path; wrapped if periodic)."""
        if not self.segments:
            return (*self.point, math.cos(self.heading), math.sin(self.heading), 0.0)
        s = s % self.length if self.periodic else min(max(s, 0.0), self.length)
        i, d = self._index(s)
        return self.segments[i].at(d)

    def speed(self, s: float) -> float:
        """U_d(s): the segment's cap, braking at ACCEL_M_S2 for what comes (turns, the end)."""
        if not self.segments:
            return 0.0
        if self.periodic:
            s %= self.length
        i, _ = self._index(s)
        u = self.speeds[i]
        for j in range(i + 1, len(self.segments)):
            u = min(u, math.sqrt(self.entry[j] ** 2 + 2.0 * ACCEL_M_S2 * (self.starts[j] - s)))
        if not self.periodic:
            u = min(u, math.sqrt(2.0 * ACCEL_M_S2 * max(0.0, self.length - s)))
        return u

    def distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest point of the path."""
        if not self.segments:
            return math.hypot(x - self.point[0], y - self.point[1])
        return min(seg.distance(x, y) for seg in self.segments)


def _start_turn(p0, heading: float, goal, speed: float, turn: int = 0, spiral: bool = False):
    """Arc from p0 along ``heading`` turning onto the straight line to ``goal`` (circle-straight
    Dubins start; to the goal's side, or ``turn`` +1 starboard / -1 port): its segments, the
    point where it leaves for the line and its sweep (rad); None when already heading there.
    With ``spiral`` the arc ends in a clothoid, its curvature falling to 0 at START_EXIT_RATE
    over at most START_EXIT_SHARE of the sweep, and the line starts where that ends."""
    hx, hy = math.cos(heading), math.sin(heading)
    gx, gy = goal[0] - p0[0], goal[1] - p0[1]
    cross, dot = hx * gy - hy * gx, hx * gx + hy * gy
    if abs(math.atan2(cross, dot)) < 1e-3:
        return None
    if not turn:
        turn = 1 if cross >= 0.0 else -1  # towards the side the goal is on (+1 starboard)
    nx, ny = -hy * turn, hx * turn  # unit normal towards the centre
    side = gx * nx + gy * ny
    radius = speed / TURN_RATE_RAD_S
    if side > 0.0:  # the circle through p0 tangent to heading through the goal has radius |g|^2/(2 side):
        radius = min(radius, 0.25 * (gx * gx + gy * gy) / side)  # half that leaves a leg to the goal
    cx, cy = p0[0] + radius * nx, p0[1] + radius * ny
    dist = math.hypot(goal[0] - cx, goal[1] - cy)
    a0 = math.atan2(p0[1] - cy, p0[0] - cx)
    gamma = math.atan2(goal[1] - cy, goal[0] - cx)
    beta = math.acos(min(1.0, radius / dist))
    a1 = gamma - turn * beta  # tangent point: the heading there points at the goal
    sweep = (turn * (a1 - a0)) % (2.0 * math.pi)
    arc = _Arc((cx, cy), radius, a0, turn, sweep)
    exit_m = min(1.0 / (radius * START_EXIT_RATE), START_EXIT_SHARE * sweep * 2.0 * radius) if spiral else 0.0
    if exit_m > 1e-6:  # a clothoid of exit_m turns exit_m / (2 radius): the arc's sweep phi solved for the line
        phi, k0 = sweep - exit_m / (2.0 * radius), turn / radius
        for _ in range(100):
            a = _Arc((cx, cy), radius, a0, turn, phi)
            ex, ey, etx, ety, _ = a.at(a.length)
            sp = _Spiral((ex, ey), math.atan2(ety, etx), k0, 0.0, exit_m)
            fx, fy, ftx, fty, _ = sp.at(sp.length)
            g = math.remainder(math.atan2(goal[1] - fy, goal[0] - fx) - math.atan2(fty, ftx), 2.0 * math.pi)
            if abs(g) < 1e-10:
                return (a, sp), (fx, fy), phi + exit_m / (2.0 * radius)
            phi = max(phi + turn * g, 1e-9)
    return (arc,), arc.at(arc.length)[:2], sweep


def _corner_after(leave, pts) -> float:
    """The turn at pts[1] (rad, + to starboard) from the straight leave -> pts[1] onto the leg
    pts[1] -> pts[2] (0 without one)."""
    if len(pts) < 3:
        return 0.0
    d = math.atan2(pts[1][1] - leave[1], pts[1][0] - leave[0])
    n = math.atan2(pts[2][1] - pts[1][1], pts[2][0] - pts[1][0])
    return math.remainder(n - d, 2.0 * math.pi)


def _pick_start(pts, heading: float, speed: float):
    """The start turn (``_start_turn``) to the side with the least of its sweep plus
    START_CORNER_WEIGHT times the first corner after it (the goal's side when they are equal),
    ending in a clothoid when that corner turns the same way."""
    first = _start_turn(pts[0], heading, pts[1], speed)
    if first is None or len(pts) < 3:
        return first
    other = _start_turn(pts[0], heading, pts[1], speed, -first[0][0].turn)
    if other is not None:
        cost = [c[2] + START_CORNER_WEIGHT * abs(_corner_after(c[1], pts)) for c in (first, other)]
        if cost[1] < cost[0] - 1e-6:
            first = other
    turn = first[0][0].turn
    if START_EXIT_RATE > 0.0 and turn * _corner_after(first[1], pts) > 0.0:
        first = _start_turn(pts[0], heading, pts[1], speed, turn, spiral=True)
    return first


def legs(start: tuple[float, float], waypoints: Sequence[tuple[float, float]], speed: float, wp_radius: float,
         heading: float | None = None) -> Path:
    """Path from ``start`` through ``waypoints`` at ``speed``: legs joined by turns; with a
    ``heading``, it leaves ``start`` along it and turns onto the first leg."""
    pts = [tuple(map(float, start))]
    for p in waypoints:
        p = (float(p[0]), float(p[1]))
        if not all(map(math.isfinite, p)):
            raise ValueError(f"waypoint {p!r} is not finite")
        if math.hypot(p[0] - pts[-1][0], p[1] - pts[-1][1]) > MIN_LEG_M:
            pts.append(p)
    h0 = 0.0 if heading is None else heading
    if len(pts) == 1:
        return Path((), (), (), pts[0], h0)
    segments, speeds, entry = [], [], []
    start_turn = 0.0
    if heading is not None and (first := _pick_start(pts, heading, speed)) is not None:
        turn_segments, leave, _ = first
        for seg in turn_segments:
            segments.append(seg)
            speeds.append(min(speed, TURN_RATE_RAD_S * turn_segments[0].radius))
            entry.append(speeds[-1])
            start_turn += seg.length
        pts[0] = leave
    # legs and turns: each turn may use half of a leg it shares with another turn, all of
    # the first and the last leg; cursor is where the next line starts
    cursor, n = pts[0], len(pts)
    for i in range(1, n):
        a, b = pts[i - 1], pts[i]
        ux, uy, len_in = _unit(b[0] - a[0], b[1] - a[1])
        end, arc = b, None
        if i < n - 1:
            c = pts[i + 1]
            vx, vy, len_out = _unit(c[0] - b[0], c[1] - b[1])
            theta = math.atan2(ux * vy - uy * vx, ux * vx + uy * vy)
            if _STRAIGHT < abs(theta) < math.pi - 1e-3:
                room = min(len_in if i == 1 else 0.5 * len_in, len_out if i == n - 2 else 0.5 * len_out)
                to_corner, apex = _turn_shape(theta)
                length = min(CORNER_SHARE * wp_radius / apex, room / to_corner)
                end = (b[0] - ux * to_corner * length, b[1] - uy * to_corner * length)
                arc = _Turn(end, math.atan2(uy, ux), theta, length)
        if math.hypot(end[0] - cursor[0], end[1] - cursor[1]) > MIN_LEG_M:
            segments.append(_Line(cursor, end))
            speeds.append(speed)
            entry.append(speed)
        if arc is not None:
            segments.append(arc)
            speeds.append(min(speed, TURN_RATE_RAD_S / arc.peak_curvature))
            entry.append(speeds[-1])
            cursor = arc.at(arc.length)[:2]
        else:
            cursor = end
    _fix_entries(segments, entry)
    return Path(segments, speeds, entry, pts[0], h0, start_turn=start_turn)


def _fix_entries(segments, entry) -> None:
    """A segment whose start tangent differs from the previous segment's end tangent (a
    reversal with no room to turn) is entered at rest."""
    for j in range(1, len(segments)):
        tx0, ty0 = segments[j - 1].at(segments[j - 1].length)[2:4]
        tx1, ty1 = segments[j].at(0.0)[2:4]
        if tx0 * tx1 + ty0 * ty1 < 1.0 - 1e-6:
            entry[j] = 0.0


def stop(start: tuple[float, float], heading: float, speed: float) -> Path:
    """Straight on along ``heading`` from ``start`` at ``speed``, braking at ACCEL_M_S2 to a
    stop v^2 / (2 a) further on (HOLD), and standing there."""
    d = speed * speed / (2.0 * ACCEL_M_S2)
    if d <= MIN_LEG_M:
        return Path((), (), (), tuple(start), heading)
    end = (start[0] + d * math.cos(heading), start[1] + d * math.sin(heading))
    return Path((_Line(start, end),), (speed,), (speed,), tuple(start), heading)


def loiter(start: tuple[float, float], heading: float, radius: float, speed: float) -> Path:
    """A circle of ``radius`` through ``start``, tangent to ``heading`` there, turning to
    starboard, flown round and round at ``speed`` (at most TURN_RATE_RAD_S * radius)."""
    cx, cy = start[0] - math.sin(heading) * radius, start[1] + math.cos(heading) * radius
    arc = _Arc((cx, cy), radius, math.atan2(start[1] - cy, start[0] - cx), 1, 2.0 * math.pi)
    u = min(speed, TURN_RATE_RAD_S * radius)
    return Path((arc,), (u,), (u,), (cx, cy), heading, periodic=True)


class Target:
    """The virtual target on ``path``: s from 0 at time ``t0``, entering at speed ``speed``."""

    __slots__ = ("path", "t", "s", "sd", "sdd", "lead", "preview", "law", "boat", "psi_d", "u_d", "cross",
                 "beta_f", "vf", "blend", "err", "e_int", "psi_prev")

    def __init__(self, path: Path, t0: float, speed: float = 0.0, preview: float = 0.0, law=None):
        self.path = path
        self.t = float(t0)
        self.s = 0.0
        self.sd = max(0.0, float(speed))  # s', m/s (arc length: |p_d'| = 1)
        self.sdd = 0.0
        self.lead = 0.0  # e_along at the last update
        self.preview = max(0.0, float(preview))  # s: the velocity points along the tangent this far ahead
        self.law = law  # the law's position gain c(|z_e|): line-of-sight steering handed to it (None: off)
        self.boat = None  # the boat's state at the last update
        self.psi_d = self.u_d = self.cross = 0.0
        self.beta_f = self.vf = None  # low-passed crab angle (less the modelled one) and sway
        self.blend = 0.0
        self.err = None  # heading asked less the boat's, unwrapped
        self.e_int = 0.0  # integral of the cross-track error (integral LOS)
        self.psi_prev = None  # the heading asked at the last sample (on a start turn its rate is bounded)
        if self.sd < REST_M_S and path.segments:  # from rest: where the update law holds a target for a still boat
            self.sd = 0.0
            self.s = min(path.top_speed / K_S, path.length)

    @property
    def done(self) -> bool:
        """At the end of a path that ends, at rest."""
        p = self.path
        return not p.periodic and self.s >= p.length and self.sd == 0.0

    def update(self, t: float, boat: Sequence[float]) -> None:
        """One control sample at time t with the boat at (boat[0], boat[1])."""
        dt = t - self.t
        if not dt > 0.0:
            dt = 0.0
        elif dt > DT_MAX_S:  # after a gap (disarmed, MANUAL, no estimate) the target does not jump
            dt = DT_MAX_S
        p = self.path
        s = self.s + self.sd * dt
        if not p.periodic:
            s = min(s, p.length)
        x, y, tx, ty, _ = p.at(s)
        self.lead = tx * (x - boat[0]) + ty * (y - boat[1])
        u_d = p.speed(s)
        if self.err is not None:  # steering (line of sight): the target waits while the boat faces away
            u_d *= max(WAIT_SHARE, math.cos(min(abs(self.err), 0.5 * math.pi))) ** WAIT_POWER
        law = u_d - K_S * self.lead  # unit-tangent gradient update law, |p_d'(s)| = 1
        if math.hypot(x - boat[0], y - boat[1]) > p.leash:  # the leash: on a bend e_along understates the lead
            law = min(law, 0.0)
        # a boat ahead speeds the target up to the path's top speed, and it can always stop at the
        # end; faster than that (entered faster) it brakes at BRAKE_M_S2
        cap = p.top_speed if p.periodic else min(p.top_speed, math.sqrt(2.0 * ACCEL_M_S2 * (p.length - s)))
        sd = max(min(law, self.sd + ACCEL_M_S2 * dt, cap), self.sd - BRAKE_M_S2 * dt, 0.0)
        if not p.periodic and s >= p.length:
            sd = 0.0
        self.sdd = (sd - self.sd) / dt if dt > 0.0 else 0.0
        self.s, self.sd, self.t = s, sd, t
        if self.law is not None and len(boat) >= 6:
            self._steer(dt, boat, x, y, tx, ty)

    def carry(self, old: "Target") -> None:
        """Go on steering as ``old`` did: its low-passed crab angle and sway, its heading error."""
        self.beta_f, self.vf, self.err, self.e_int, self.psi_prev = old.beta_f, old.vf, old.err, old.e_int, old.psi_prev

    def _steer(self, dt: float, boat, x: float, y: float, tx: float, ty: float) -> None:
        """The line-of-sight heading psi_d and surge u_d for this sample (module docstring)."""
        self.boat = boat
        bx, by, psi, u, v = boat[0], boat[1], boat[2], boat[3], boat[4]
        p = self.path
        e = -ty * (bx - x) + tx * (by - y)  # to starboard of the path
        self.cross = e
        k_now = p.at(self.s)[4]
        cx, cy, kp = tx, ty, k_now
        if self.preview > 0.0 and self.sd > 0.0:
            cx, cy, kp = p.at(self.s + self.sd * self.preview)[2:5]
        delta = LOS_LOOKAHEAD_M
        if LOS_INT > 0.0 and dt > 0.0 and abs(e) < LOS_INT_BAND_M:  # integral LOS: the steady crab left over
            ei = self.e_int + dt * self.sd * delta * e / ((e + LOS_INT * self.e_int) ** 2 + delta * delta)
            self.e_int = min(max(ei, -LOS_INT_MAX_M / LOS_INT), LOS_INT_MAX_M / LOS_INT)
        chi = math.atan2(cy, cx) - math.atan((e + LOS_INT * self.e_int) / delta)
        dist = math.hypot(x - bx, y - by)
        chase = dist > p.leash  # beyond its leash the target waits: the boat makes for it (pure pursuit)
        if chase:
            chi = math.atan2(y - by, x - bx)
        if self.beta_f is None:
            self.beta_f = 0.0
        beta_now = math.atan2(v, max(u, LOS_U_MIN_CRAB)) + math.atan(LOS_SWAY_K * k_now)  # less the modelled
        if dt > 0.0:
            self.beta_f += (1.0 - math.exp(-dt / LOS_CRAB_S)) * (beta_now - self.beta_f)
        gain = LOS_CRAB_GAIN
        if p.top_speed > 0.0:
            gain *= min(1.0, max(u, 0.0) / (LOS_CRAB_FULL_SHARE * p.top_speed))
        beta = gain * self.beta_f - math.atan(LOS_SWAY_K * kp)
        psi_d = chi - beta
        # the heading error followed continuously (a turn keeps its direction through +-pi) and
        # the heading asked at most LOS_MAX_ERR from the boat's, so the law's wrapped error keeps its sign
        raw = psi_d - psi
        ref = 0.0 if self.err is None else self.err
        self.err = err = ref + (raw - ref + math.pi) % (2.0 * math.pi) - math.pi
        off = min(max(err, -LOS_MAX_ERR), LOS_MAX_ERR)  # the heading asked less the boat's
        if self.s < p.start_turn:  # the start turn: at the rate the boat's surge allows, from its heading
            was = 0.0 if self.psi_prev is None else math.remainder(self.psi_prev - psi, 2.0 * math.pi)
            step = dt * (LOS_START_R_MIN + LOS_START_KAPPA * max(u, 0.0))
            off = min(max(was + min(max(off - was, -step), step), -LOS_MAX_ERR), LOS_MAX_ERR)
        self.psi_d = self.psi_prev = psi + off
        if self.vf is None:
            self.vf = v
        elif dt > 0.0:
            self.vf += (1.0 - math.exp(-dt / LOS_CRAB_S)) * (v - self.vf)
        ground = max(LOS_MIN_U, self.sd + LOS_ALONG * self.lead)  # the speed over ground asked
        if chase:  # no faster than the boat can turn onto the circle through the target
            eta = chi - psi  # the target's bearing off the bow; abaft the beam the turn passes abeam
            sin_eta = abs(math.sin(eta)) if math.cos(eta) >= 0.0 else 1.0
            ground = max(LOS_MIN_U, min(p.top_speed, LOS_ALONG * dist,
                                        CHASE_TURN_SHARE * TURN_RATE_RAD_S * dist / (2.0 * max(sin_eta, 1e-9))))

        self.u_d = max(math.sqrt(max(ground * ground - self.vf * self.vf, 0.0)), LOS_SURGE_SHARE * ground)
        self.blend = 1.0 if p.periodic else min(1.0, max(0.0, (p.length - self.s) / LOS_BLEND_M))


    def __call__(self, t: float) -> RefSample:
        tau = t - self.t
        s = self.s + self.sd * tau if tau > 0.0 else self.s
        x, y, tx, ty, k = self.path.at(s)
        sd, sdd = self.sd, self.sdd
        if not self.path.periodic and s >= self.path.length:  # at the end, at rest
            sd = sdd = 0.0
        if self.preview > 0.0 and sd > 0.0:  # the course preview: tangent and curvature further on
            tx, ty, k = self.path.at(s + sd * self.preview)[2:]
        k2 = k * sd * sd  # p_d'' s'^2: curvature times the normal (-T_y, T_x)
        xd, yd = tx * sd, ty * sd
        if self.boat is not None and tau <= 0.0 and self.blend > 0.0:
            # the velocity the law turns into psi* = psi_d, u* = u_d: a0 = u_d e(psi_d) + v n(psi_d),
            # and its position term c z_e added back
            b = self.boat
            c, sn = math.cos(self.psi_d), math.sin(self.psi_d)
            ax, ay = self.u_d * c - b[4] * sn, self.u_d * sn + b[4] * c
            ex, ey = b[0] - x, b[1] - y
            g = self.law(math.hypot(ex, ey))
            w = self.blend
            xd, yd = w * (ax + g * ex) + (1.0 - w) * xd, w * (ay + g * ey) + (1.0 - w) * yd
        return x, y, xd, yd, tx * sdd - ty * k2, ty * sdd + tx * k2

    def course(self) -> tuple[float, float, float]:
        """(x, y, course) of the target now, and its speed is ``sd``."""
        x, y, tx, ty, _ = self.path.at(self.s)
        return x, y, math.atan2(ty, tx)

    def __repr__(self) -> str:
        return f"Target(s={self.s:.3f}/{self.path.length:.3f} m, s'={self.sd:.3f} m/s)"
