"""Collision detection and contact force estimation from joint torques (SPEC section 2)."""

from coexist.observer.calibration import Thresholds, calibrate
from coexist.observer.collision_detector import (
    CollisionDetector,
    Detection,
    Event,
    detect_events,
)
from coexist.observer.contact_isolation import Isolation, isolate_contact
from coexist.observer.contact_refiner import ContactRefiner, Refinement
from coexist.observer.force_estimator import ForceEstimate, complete_along_normal, estimate_force
from coexist.observer.inertia_error_bound import InertiaErrorBound
from coexist.observer.link_switch_test import LinkSwitchTest
from coexist.observer.momentum_observer import MomentumObserver

__all__ = [
    "CollisionDetector",
    "ContactRefiner",
    "Detection",
    "Event",
    "ForceEstimate",
    "InertiaErrorBound",
    "Isolation",
    "LinkSwitchTest",
    "MomentumObserver",
    "Refinement",
    "Thresholds",
    "calibrate",
    "complete_along_normal",
    "detect_events",
    "estimate_force",
    "isolate_contact",
]
