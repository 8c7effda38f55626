"""The node's status message (report/status.py), ROS-free: what it says before the first
uncertainty, against what the estimator does."""

from __future__ import annotations

import numpy as np
from support import payload_recording

from fayet_ros import Identifier, PoseBatch, WrenchBatch
from fayet_ros.pipeline.parameters import PARAMETERS, settings_from
from fayet_ros.report.status import node_status

COUNTS = dict.fromkeys(('published', 'matrices', 'contacts', 'pose', 'wrench'), 0)


def test_before_the_first_uncertainty_the_status_says_how_much_data_it_needs():
    rec = payload_recording(duration=8.0)
    # the node's defaults (the sensor's bias estimated: 16 unknowns), windows of 0.5 s
    defaults = {name: p[0] for name, p in PARAMETERS.items()}
    settings, _ = settings_from({**defaults, 'window': 0.5, 'min_duration': 1.0})
    ident = Identifier(settings)
    messages: list[tuple[float, str]] = []
    t0 = rec.pose_stamps[0]
    for end in np.arange(1, 17) * 500_000_000 + t0:  # as the node: pushes of 0.5 s
        p = (rec.pose_stamps >= end - 500_000_000) & (rec.pose_stamps < end)
        w = (rec.wrench_stamps >= end - 500_000_000) & (rec.wrench_stamps < end)
        pose = PoseBatch(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p])
        wrench = WrenchBatch(rec.wrench_stamps[w], rec.forces[w], rec.torques[w])
        if ident.push(pose, wrench) and ident.estimate is not None:
            status = node_status(ident, counts=COUNTS, max_condition=1e6, silent={})
            messages.append((ident.estimate.duration, status.message))
    waiting = [(t, m) for t, m in messages if 'an uncertainty needs' in m]
    known = [t for t, m in messages if 'an uncertainty needs' not in m]
    assert waiting and known, messages
    # 16 unknowns: n + 2 = 18 blocks of the shortest length, 0.25 s: 4.5 s of data
    assert all('needs 18 blocks of 0.25 s of data, 4.5 s,' in m for _, m in waiting), waiting
    assert max(t for t, _ in waiting) < 4.5 <= min(known) + 0.5, messages
