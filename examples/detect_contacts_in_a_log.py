"""Contact detection on recorded robot data: thresholds from one contact-free log, events in
another (the momentum observer, SPEC section 2).

    python examples/detect_contacts_in_a_log.py CALIBRATION_LOG LOG [--robot lwr4p]

e.g. with the project's real LWR4+ logs beside the checkout:

    python examples/detect_contacts_in_a_log.py \
        ../shared/real/lwr4plus_free_motion/m1.npz ../shared/real/lwr4plus_free_motion/m2.npz
"""

from __future__ import annotations

import argparse

from coexist.logs import load_joint_log
from coexist.observer import CollisionDetector, MomentumObserver, calibrate, detect_events
from coexist.robot import load_robot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibration_log", help="a contact-free log (.npz or .csv)")
    ap.add_argument("log", help="the log to search for contacts")
    ap.add_argument("--robot", default="lwr4p", help="lwr4p, panda, or a URDF/MJCF path")
    args = ap.parse_args()

    robot = load_robot(args.robot)
    # thresholds: 1.5 x the largest residual of the contact-free log, + 0.05 Nm per joint
    th = calibrate(robot, load_joint_log(args.calibration_log, n_joints=robot.n))
    print("thresholds [Nm]:", " ".join(f"{x:.2f}" for x in th.r_low))

    log = load_joint_log(args.log, n_joints=robot.n)
    obs = MomentumObserver(robot, th.gains, torque_offset=th.torque_offset)
    r = obs.run(log.t, log.q, log.dq, log.tau)  # (N, n) residual [Nm]
    events = detect_events(log.t - log.t[0], r, CollisionDetector(th.r_low))
    print(f"{log.source}: {len(events)} contact event(s)")
    for e in events:
        print(f"  {e.start:8.3f} s .. {e.end:8.3f} s")


if __name__ == "__main__":
    main()
