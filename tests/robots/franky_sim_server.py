"""franky-sim started by the tests themselves: a MuJoCo FR3 serving the libfranka protocol on loopback,
and a scripted "person" who guides the arm by hand.

The server runs in a child process (franky-sim's ``SimulationServer.run_async`` there), together with
:class:`ScriptedHand`, a pre-step callback of its physics that applies a spring-damper wrench at the TCP
towards a moving target pose, the way a hand on the flange would; the test commands the hand through a
pipe (:class:`Server`). The robot's TCP command ports are bound to a loopback address only (127.0.0.1, or
the next free 127.0.0.x when another test run holds it); :func:`running_server` always stops the
process, also when the test fails.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager

import numpy as np

from skillseq.geometry import frames, manifold, quaternion

LOOPBACK = ["127.0.0.1"] + [f"127.0.0.{i}" for i in range(2, 20)]


def smoothstep(u: float) -> float:
    """Minimum-jerk profile 10u³ − 15u⁴ + 6u⁵ on [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return u * u * u * (10 - 15 * u + 6 * u * u)


class ScriptedHand:
    """A person's hand on the flange: a spring-damper wrench at the TCP towards a target pose.

    ``guide(start, goal, duration, delay)`` holds the target at ``start`` for ``delay`` seconds of simulated
    time, moves it to ``goal`` (world poses (7,), w-first) along the geodesic with a minimum-jerk profile
    over ``duration`` seconds, then holds it; ``release()`` lets go. Stiffness 400 N/m and 40 Nm/rad, damping 40 N·s/m and
    3 N·m·s/rad: a firm but human grip (the arm's joint friction leaves millimetres of lag).
    """

    STIFFNESS, DAMPING = 400.0, 40.0
    ROT_STIFFNESS, ROT_DAMPING = 40.0, 3.0

    def __init__(self, sim, body: int, tcp_in_body: np.ndarray) -> None:
        self.sim = sim
        self.body = body
        self.tcp_in_body = tcp_in_body          # pose (7,) of the TCP in the hand body's frame
        self._lock = threading.Lock()
        self._path = None

    def guide(self, start: np.ndarray, goal: np.ndarray, duration: float, delay: float = 0.0) -> None:
        with self._lock:
            self._path = (np.asarray(start, float), np.asarray(goal, float), float(duration), float(delay), None)

    def release(self) -> None:
        with self._lock:
            self._path = None
        self.sim.data.xfrc_applied[self.body] = 0.0

    def tcp_pose(self) -> np.ndarray:
        data = self.sim.data
        body = np.concatenate([data.xpos[self.body], data.xquat[self.body]])   # MuJoCo quaternions are w-first
        return frames.compose(body, self.tcp_in_body)

    def __call__(self, sim) -> None:
        import mujoco
        with self._lock:
            if self._path is None:
                return
            start, goal, duration, delay, t0 = self._path
            if t0 is None:
                t0 = sim.data.time
                self._path = (start, goal, duration, delay, t0)
        data = sim.data
        u = smoothstep((data.time - t0 - delay) / duration)
        target = manifold.exp(start, u * manifold.log(start, goal))
        tcp = self.tcp_pose()
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(sim.model, data, mujoco.mjtObj.mjOBJ_BODY, self.body, velocity, 0)
        angular, linear = velocity[:3], velocity[3:]           # world frame, linear at the body origin
        tcp_velocity = linear + np.cross(angular, tcp[:3] - data.xpos[self.body])
        force = self.STIFFNESS * (target[:3] - tcp[:3]) - self.DAMPING * tcp_velocity
        # rotation error as a world rotation vector: R(target) R(tcp)ᵀ = exp([e]×), e = 2 R(q_tcp) Log(q_tcp* ⊗ q_target)
        error = 2.0 * quaternion.rotate(tcp[3:7], manifold.quat_log(
            quaternion.multiply(quaternion.conjugate(tcp[3:7]), target[3:7])))
        torque = self.ROT_STIFFNESS * error - self.ROT_DAMPING * angular
        # xfrc_applied acts at the body's centre of mass: move the TCP force there
        data.xfrc_applied[self.body, :3] = force
        data.xfrc_applied[self.body, 3:] = torque + np.cross(tcp[:3] - data.xipos[self.body], force)


def _serve(connection) -> None:
    """The server process: franky-sim with a scripted hand, commanded over ``connection`` until "stop"."""
    import franky
    import franky_sim
    import mujoco
    from franky_sim.mujoco_simulator import MujocoSimulator

    sim = MujocoSimulator(enable_visualization=False)
    sim.init()
    try:
        sim.add_robot()
        server = franky_sim.SimulationServer(sim, hostname_candidates=LOOPBACK)
        server.init()
        try:
            server.run_async(realtime=True)
            hostname = server.robot_servers[0].hostname
            body = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "robot0_hand")
            # the TCP in the hand body's frame, from the robot's own forward kinematics at the start
            probe = franky.Robot(hostname, realtime_config=franky.RealtimeConfig.Ignore)
            affine = probe.current_pose.end_effector_pose
            tcp = np.concatenate([np.asarray(affine.translation).ravel(),
                                  quaternion.from_xyzw(np.asarray(affine.quaternion).ravel())])
            del probe
            hand_pose = np.concatenate([sim.data.xpos[body], sim.data.xquat[body]])
            hand = ScriptedHand(sim, body, frames.to_local(hand_pose, tcp))
            sim.register_pre_step_callback(hand)
            connection.send(("ready", hostname))
            while True:
                command, *arguments = connection.recv()
                if command == "stop":
                    break
                alive = server.async_thread is not None and server.async_thread.is_alive()
                if command == "guide":
                    hand.guide(*arguments)
                    connection.send(("ok", alive))
                elif command == "release":
                    hand.release()
                    connection.send(("ok", alive))
                elif command == "tcp_pose":
                    connection.send(("ok", hand.tcp_pose()))
                elif command == "alive":
                    connection.send(("ok", alive))
        finally:
            server.cleanup()
    finally:
        sim.cleanup()
        connection.close()


class Server:
    """Handle on the server process: its loopback hostname and the scripted hand (guide, release, tcp_pose)."""

    def __init__(self, process, connection, hostname: str) -> None:
        self.process, self.connection, self.hostname = process, connection, hostname

    def _ask(self, *message):
        self.connection.send(message)
        status, value = self.connection.recv()
        return value

    def guide(self, start: np.ndarray, goal: np.ndarray, duration: float, delay: float = 0.0) -> None:
        self._ask("guide", np.asarray(start, float), np.asarray(goal, float), float(duration), float(delay))

    def release(self) -> None:
        self._ask("release")

    def tcp_pose(self) -> np.ndarray:
        return self._ask("tcp_pose")

    def alive(self) -> bool:
        return self.process.is_alive() and self._ask("alive")


@contextmanager
def running_server():
    """Start franky-sim (MuJoCo, one FR3 with its hand, no viewer) on loopback in its own process — so that
    nothing in the test process competes with its 1 kHz loop for the GIL — and stop it on exit."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    ours, theirs = context.Pipe()
    process = context.Process(target=_serve, args=(theirs,), daemon=True)
    process.start()
    try:
        if not ours.poll(120):
            raise RuntimeError("franky-sim did not start within 120 s")
        status, hostname = ours.recv()
        yield Server(process, ours, hostname)
    finally:
        try:
            ours.send(("stop",))
        except (BrokenPipeError, OSError):
            pass
        process.join(30)
        if process.is_alive():          # our own child, by its handle
            process.terminate()
            process.join(10)
        ours.close()
