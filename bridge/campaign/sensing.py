"""The realistic boat's sensing over many boats: each boat's sensors (`plant_sim.sensors`), the
wire's HIL_GPS and HIL_SENSOR as the autopilot reads them (`bridge.link.wire`) and its
estimator (`autopilot.estimator`), for the campaign engine's compiled loop (``sense``).

Nothing here is an equation. The sensors' and the wire's plain functions (readings,
conversions and the autopilot's limits on what it takes) are compiled into the loop
(`autopilot.jit.jitable`), the estimator's kernels are the single run's, and each boat's
sensors, noise generators and estimator are built as its single run builds them
(`plant_sim.node.build_sensors`, `autopilot.estimator.Estimator`) and stacked into rows; the
outages are the single run's `Gnss.in_outage` at each sample's time. A sensor draws its noise
from its own generator in the order the single run draws it; here the draws a chunk of samples
needs are taken ahead, per boat and generator (``draw``, counted with `plant_sim.sensors`'
draws per reading), which gives the same numbers (a generator's block is its scalar draws in
turn); after each chunk ``check`` holds the draws used to the draws taken.

Boats of a batch share the sensors' schedule (rates, latency, outages, heading source); a
campaign that varies one flies on the single-run core (``refusal``).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from autopilot import estimator as ekf
from autopilot.geodesy import to_global, to_local
from autopilot.jit import jitable, kernel
from bridge.link import wire
from bridge.link.wire import GNSS_FIX_TYPES, usec
from bridge.scenario import Scenario
from plant_sim import sensors as sensor_models
from plant_sim.node import build_sensors
from plant_sim.sensors import GNSS_DRIFT_DRAWS, GNSS_FIX_DRAWS, HEADING_DRAWS, IMU_DRAWS

for _fn in (sensor_models.wrap, sensor_models.gauss_markov, sensor_models.gnss_reading,
            sensor_models.heading_reading, sensor_models.inertial_reading, sensor_models.body_acceleration,
            wire.magnetic_field, wire.compass_heading, wire._cms, wire.gnss_integers, wire.gnss_local, usec,
            wire.imu_readable, wire.field_readable, wire.position_readable, to_global, to_local):
    jitable(_fn, inline=True)
gauss_markov, gnss_reading, heading_reading, inertial_reading, body_acceleration = (
    sensor_models.gauss_markov, sensor_models.gnss_reading, sensor_models.heading_reading,
    sensor_models.inertial_reading, sensor_models.body_acceleration)
magnetic_field, compass_heading, gnss_integers, gnss_local = (wire.magnetic_field, wire.compass_heading,
                                                              wire.gnss_integers, wire.gnss_local)
imu_readable, field_readable, position_readable = wire.imu_readable, wire.field_readable, wire.position_readable
# what ``sense`` found: the estimate healthy, not healthy, or the sample's HIL_SENSOR refused
HEALTHY, UNHEALTHY, REFUSED = 0, 1, 2

# a boat's sensor constants (row of SC)
# (fix_3d: 1 when the receiver grade's fix type reads as a 3-D fix, `bridge.link.wire.read_gnss`)
SC_FIELDS = ("position_std", "velocity_std", "drift_a", "drift_w", "heading_std", "heading_bias", "compass_std",
             "compass_bias", "gyro_noise", "gyro_walk", "accel_noise", "accel_walk", "lat0", "lon0", "fix_3d")
(POSITION_STD, VELOCITY_STD, DRIFT_A, DRIFT_W, HEADING_STD, HEADING_BIAS, COMPASS_STD, COMPASS_BIAS, GYRO_NOISE,
 GYRO_WALK, ACCEL_NOISE, ACCEL_WALK, LAT0, LON0, FIX_3D) = range(len(SC_FIELDS))
# its sensor state (row of SS): the GNSS drift, the IMU's biases, the cursors in its noise rows
SS_FIELDS = ("drift_x", "drift_y", "gyro_bias", "ax_bias", "ay_bias", "cur_gnss", "cur_imu", "cur_compass")
DRIFT_X, DRIFT_Y, GYRO_BIAS, AX_BIAS, AY_BIAS, CUR_GNSS, CUR_IMU, CUR_COMPASS = range(len(SS_FIELDS))
# the schedule every boat shares: samples between GNSS fixes, their delay, the fixes in
# flight, dual-antenna heading (0/1), samples between IMU readings, compass (0/1), between its readings
SCHEDULE = ("gnss_every", "gnss_delay", "depth", "dual", "imu_every", "compass", "compass_every")
GNSS_EVERY, GNSS_DELAY, DEPTH, DUAL, IMU_EVERY, COMPASS, COMPASS_EVERY = range(len(SCHEDULE))
FIX_T, FIX_OK, FIX_X, FIX_Y, FIX_VN, FIX_VE, FIX_HEADING = range(7)  # a fix in flight (RING; FIX_OK 0: no fix)


def _schedule(s) -> tuple:
    """The sensors' schedule of a single run's suite, with its outages."""
    g = s.gnss
    return ((g.every, g.delay, g.delay // g.every + 1, int(g.heading_std is not None), s.imu.every,
             int(s.compass is not None), s.compass.every if s.compass is not None else 1), g.outages)


def refusal(scenarios: Sequence[Scenario]) -> str | None:
    """Why these boats' sensing cannot share a batch, or None."""
    schedules = {_schedule(build_sensors(s)) for s in scenarios}
    if len(schedules) > 1:
        return "the boats' sensors differ in rates, latency, outages or heading source"
    return None


class BatchSensing:
    """Many boats' sensors and estimators as rows (``arrays``, for ``sense``), on the plant's
    sample times ``times``; ``draw(k0, k1)`` takes the noise samples ``k0`` to ``k1`` need from
    every boat's generators, ``check(k0, k1)`` that ``sense`` used exactly those."""

    def __init__(self, scenarios: Sequence[Scenario], times: np.ndarray):
        suites = [build_sensors(s) for s in scenarios]  # what each single run builds, its first draws made
        n = len(scenarios)
        self.schedule_tuple, _ = _schedule(suites[0])
        self.schedule = np.array(self.schedule_tuple, dtype=np.int64)
        # the single run's outage test at each sample's time (Fix.t is the plant's time)
        self.outage = np.array([suites[0].gnss.in_outage(float(t)) for t in times], dtype=np.bool_)
        self.SC = np.zeros((n, len(SC_FIELDS)))
        self.SS = np.zeros((n, len(SS_FIELDS)))
        self.gens = []
        for i, (sc, s) in enumerate(zip(scenarios, suites)):
            g, imu, compass = s.gnss, s.imu, s.compass
            lat0, lon0 = sc.sensors["origin"]
            fix_3d = GNSS_FIX_TYPES[sc.sensors["gnss"]["grade"]] >= wire.mavlink.GPS_FIX_TYPE_3D_FIX
            self.SC[i] = (g.position_std, g.velocity_std, g.drift_a, g.drift_w,
                          g.heading_std if g.heading_std is not None else 0.0, g.heading_bias,
                          compass.std if compass is not None else 0.0, compass.bias if compass is not None else 0.0,
                          imu.gyro.noise_std, imu.gyro.walk_std, imu.accel[0].noise_std, imu.accel[0].walk_std,
                          lat0, lon0, fix_3d)
            self.SS[i, :AY_BIAS + 1] = (*g.drift, imu.gyro.bias, imu.accel[0].bias, imu.accel[1].bias)
            self.gens.append((g.rng, imu.rng, compass.rng if compass is not None else None))
        self.RING = np.zeros((n, int(self.schedule[DEPTH]), 7))
        est = [ekf.Estimator(s.estimator) for s in scenarios]
        self.ES = np.stack([e.s for e in est])
        self.EP = np.stack([e.P for e in est])
        self.EW = np.zeros((n, 3, ekf.N, ekf.N))
        self.EA = np.stack([e.a for e in est])
        self.EC = np.stack([e.c for e in est])
        self.NG = self.NI = self.NCo = np.zeros((n, 0))
        self.taken = (0, 0, 0)  # the draws of the last ``draw``
        self.arrays = ()
        self._arrays()

    def _arrays(self):
        self.arrays = (self.schedule, self.SC, self.SS, self.outage, self.RING, self.NG, self.NI, self.NCo, self.ES,
                       self.EP, self.EW, self.EA, self.EC)

    def needs(self, k0: int, k1: int) -> tuple[int, int, int]:
        """The noise samples (GNSS, IMU, compass) one boat draws over samples k0 .. k1 - 1."""
        every, _, _, dual, imu_every, compass, compass_every = self.schedule_tuple
        fix = GNSS_FIX_DRAWS + HEADING_DRAWS * dual
        m_g = sum(GNSS_DRIFT_DRAWS + (0 if self.outage[k] else fix) for k in range(-(-k0 // every) * every, k1, every))
        m_i = IMU_DRAWS * len(range(-(-k0 // imu_every) * imu_every, k1, imu_every))
        m_c = HEADING_DRAWS * len(range(-(-k0 // compass_every) * compass_every, k1, compass_every)) if compass else 0
        return m_g, m_i, m_c

    def draw(self, k0: int, k1: int) -> None:
        """Every boat's noise for samples k0 .. k1 - 1, drawn from its generators in turn."""
        m_g, m_i, m_c = self.taken = self.needs(k0, k1)
        n = len(self.gens)
        if self.NG.shape[1] < m_g or self.NI.shape[1] < m_i or self.NCo.shape[1] < m_c:
            self.NG, self.NI, self.NCo = (np.zeros((n, max(m, 1))) for m in (m_g, m_i, m_c))
            self._arrays()
        for i, (g, imu, compass) in enumerate(self.gens):
            g.standard_normal(out=self.NG[i, :m_g])
            imu.standard_normal(out=self.NI[i, :m_i])
            if compass is not None:
                compass.standard_normal(out=self.NCo[i, :m_c])
        self.SS[:, CUR_GNSS:] = 0.0

    def check(self, k0: int, k1: int) -> None:
        """RuntimeError unless every boat used exactly the draws ``draw(k0, k1)`` took."""
        used = self.SS[:, CUR_GNSS:]
        if not (used == np.array(self.taken)).all():
            raise RuntimeError(f"samples {k0}..{k1 - 1}: the sensors used other draws than were taken "
                               f"({used[0].tolist()} against {list(self.taken)})")


@kernel(inline=True)
def _next(N, SS, i, cur):
    """The boat's next noise sample of the row ``N`` whose cursor is SS[i, cur]."""
    j = int(SS[i, cur])
    SS[i, cur] = j + 1
    return N[i, j]


@kernel
def sense(i, k, t, tt, X, imu_due, acc_u, acc_v, schedule, SC, SS, outage, RING, NG, NI, NCo, ES, EP, EW, EA, EC):
    """Boat ``i`` at sample ``k`` (the plant's time ``t``, the wire's ``tt``): its sensors read
    the true state ``X[i]`` (``acc_u``, ``acc_v``: the body accelerations u', v' now, when
    ``imu_due``), their readings cross the wire (HIL_GPS, HIL_SENSOR: as the autopilot reads
    them) and the estimator takes them (``Estimator.sample``, as `autopilot.node` feeds it).
    Returns HEALTHY or UNHEALTHY (the estimate's health after the sample), or REFUSED: the
    autopilot refuses the sample's HIL_SENSOR (a reading beyond the wire's limits) and with it
    the sample's fixes, and the estimator takes nothing."""
    x, y, psi, u, v, r = X[i]
    sc, es, ep, ew, ea, ec = SC[i], ES[i], EP[i], EW[i], EA[i], EC[i]
    refused = False
    compass = np.nan
    if schedule[COMPASS] != 0 and k % schedule[COMPASS_EVERY] == 0:
        h = heading_reading(psi, sc[COMPASS_BIAS], sc[COMPASS_STD], _next(NCo, SS, i, CUR_COMPASS))
        bx, by = magnetic_field(h)
        bx, by = np.float64(np.float32(bx)), np.float64(np.float32(by))
        if field_readable(bx, by):
            compass = compass_heading(bx, by)
        else:
            refused = True
    g = ax = ay = 0.0
    if imu_due:
        ax, ay = body_acceleration(u, v, r, acc_u, acc_v)
        SS[i, GYRO_BIAS], g = inertial_reading(r, SS[i, GYRO_BIAS], sc[GYRO_WALK], sc[GYRO_NOISE],
                                               _next(NI, SS, i, CUR_IMU), _next(NI, SS, i, CUR_IMU))
        SS[i, AX_BIAS], ax = inertial_reading(ax, SS[i, AX_BIAS], sc[ACCEL_WALK], sc[ACCEL_NOISE],
                                              _next(NI, SS, i, CUR_IMU), _next(NI, SS, i, CUR_IMU))
        SS[i, AY_BIAS], ay = inertial_reading(ay, SS[i, AY_BIAS], sc[ACCEL_WALK], sc[ACCEL_NOISE],
                                              _next(NI, SS, i, CUR_IMU), _next(NI, SS, i, CUR_IMU))
        g, ax, ay = np.float64(np.float32(g)), np.float64(np.float32(ax)), np.float64(np.float32(ay))
        if not imu_readable(g, ax, ay):
            refused = True
    every = schedule[GNSS_EVERY]
    if k % every == 0:  # Gnss._measure: the fix taken now, delivered GNSS_DELAY samples later
        ring = RING[i, (k // every) % schedule[DEPTH]]
        ex, ey = SS[i, DRIFT_X], SS[i, DRIFT_Y]
        SS[i, DRIFT_X] = gauss_markov(sc[DRIFT_A], sc[DRIFT_W], ex, _next(NG, SS, i, CUR_GNSS))
        SS[i, DRIFT_Y] = gauss_markov(sc[DRIFT_A], sc[DRIFT_W], ey, _next(NG, SS, i, CUR_GNSS))
        ring[FIX_T] = t
        ring[FIX_OK] = 0.0
        if not outage[k]:
            ring[FIX_OK] = 1.0
            ring[FIX_HEADING] = np.nan
            if schedule[DUAL] != 0:
                ring[FIX_HEADING] = heading_reading(psi, sc[HEADING_BIAS], sc[HEADING_STD],
                                                    _next(NG, SS, i, CUR_GNSS))
            ring[FIX_X], ring[FIX_Y], ring[FIX_VN], ring[FIX_VE] = gnss_reading(
                x, y, psi, u, v, ex, ey, sc[POSITION_STD], sc[VELOCITY_STD], _next(NG, SS, i, CUR_GNSS),
                _next(NG, SS, i, CUR_GNSS), _next(NG, SS, i, CUR_GNSS), _next(NG, SS, i, CUR_GNSS))
    if refused:  # AutopilotNode._on_sensors: the sample and its fixes dropped
        return REFUSED
    ekf.predict(es, ep, ew, ea, ec, tt)
    if imu_due:
        ea[ekf.G], ea[ekf.AX], ea[ekf.AY] = g, ax, ay
    if compass == compass:
        ekf.heading(es, ep, ew, ea, ec, compass)
    kd = k - schedule[GNSS_DELAY]
    if kd >= 0 and kd % every == 0:  # a fix delivered now, as HIL_GPS carries it
        ring = RING[i, (kd // every) % schedule[DEPTH]]
        t_fix = usec(ring[FIX_T]) * 1e-6
        if ring[FIX_OK] != 0.0 and sc[FIX_3D] != 0.0:
            lat, lon = to_global(ring[FIX_X], ring[FIX_Y], (sc[LAT0], sc[LON0]))
            lat_e7, lon_e7, vn_cms, ve_cms, yaw = gnss_integers(lat, lon, ring[FIX_VN], ring[FIX_VE],
                                                                ring[FIX_HEADING])
            fx, fy, fvn, fve, fh = gnss_local(lat_e7, lon_e7, vn_cms, ve_cms, yaw, sc[LAT0], sc[LON0])
            if position_readable(fx, fy):  # else read_gnss refuses the fix
                ekf.gnss(es, ep, ew, ea, ec, t_fix, True, fx, fy, fvn, fve, fh)
        else:
            ekf.gnss(es, ep, ew, ea, ec, t_fix, False, 0.0, 0.0, 0.0, 0.0, np.nan)
    return HEALTHY if ekf.healthy(es, ep, ea, ec) else UNHEALTHY
