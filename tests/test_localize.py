"""ndob.localize_contact: the link, the point on its collision surface and the force, from the
joint torques of a force at known points of the Panda's links 3-7 and hand; the set of
consistent points where the torques cannot fix one; a URDF without its meshes."""

from __future__ import annotations

import re

import numpy as np
import pytest

import ndob
from ndob.contact.localize import link_surfaces
from ndob.errors import InputError
from ndob.models.urdf import from_urdf

LINKS = ("panda_link3", "panda_link4", "panda_link5", "panda_link6", "panda_link7", "panda_hand")
#: bodies moved by joint 7 (the hand and fingers are fixed to link 7)
JOINT7 = {"panda_link7", "panda_link8", "panda_hand", "panda_leftfinger", "panda_rightfinger"}


@pytest.fixture(scope="module")
def panda():
    return ndob.load_model("panda")


def _point_force(model, q, link, surf, rng):
    """A 10 N push at a random surface point of ``link`` (within 45 degrees of the normal):
    (world point, force, tau_ext)."""
    i = rng.integers(len(surf.points))
    pose = model.frame_pose(q, link)
    rot, origin = pose[:3, :3], pose[:3, 3]
    p, normal = rot @ surf.points[i] + origin, rot @ surf.normals[i]
    f = normal + 0.4 * rng.standard_normal(3)
    f = 10.0 * f / np.linalg.norm(f)
    j6 = model.frame_jacobian(q, link, "world")
    r = p - origin
    skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    return p, f, (j6[:3] - skew @ j6[3:]).T @ f


def test_points_and_forces_on_each_link(panda):
    surfaces = link_surfaces(panda)
    rng = np.random.default_rng(0)
    errors = {link: [] for link in LINKS}
    for _ in range(8):
        q = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6]) + 0.25 * rng.standard_normal(7)
        q = np.clip(q, panda.q_min + 0.05, panda.q_max - 0.05)
        for link in LINKS:
            p, f, tau = _point_force(panda, q, link, surfaces[link], rng)
            tau = tau + 0.02 * rng.standard_normal(7)
            loc = ndob.localize_contact(panda, q, tau, noise=0.02)
            joint = surfaces[link].joint
            same_body = loc.link == link or (joint == 7 and loc.link in JOINT7)
            if joint < 5:  # 3 or 4 torques for 5 unknowns: a set, with the true point in it
                assert not loc.determined and "consistent points" in loc.reason
                assert np.min(np.linalg.norm(loc.consistent - p, axis=1)) < 0.02
                continue
            # a push through a joint's own axis leaves that joint's torque in the noise: the
            # point may then be reported on the neighbouring body it also fits
            ok = bool(np.isfinite(loc.point).all())
            err = np.linalg.norm(loc.point - p) if ok else np.inf
            ferr = np.linalg.norm(loc.force - f) / 10.0 if ok else np.inf
            errors[link].append((err, ferr, same_body))
            if ok:
                pose = panda.frame_pose(q, loc.link)
                local = pose[:3, :3].T @ (loc.point - pose[:3, 3])
                np.testing.assert_allclose(loc.point_local, local, atol=1e-12)
    for link in LINKS[2:]:
        e = np.array(errors[link])
        assert np.median(e[:, 0]) <= 0.03, (link, e[:, 0])
        assert np.median(e[:, 1]) <= 0.2, (link, e[:, 1])
        assert np.mean(e[:, 2]) >= 0.6, (link, e[:, 2])


def test_urdf_without_meshes_gives_the_link_and_the_line_of_action(panda, tmp_path):
    text = open(panda.urdf_path, encoding="utf-8").read()
    text = re.sub(r'filename="[^"]*"', 'filename="package://nowhere/missing.stl"', text)
    urdf = tmp_path / "panda_nomesh.urdf"
    urdf.write_text(text, encoding="utf-8")
    model = from_urdf(urdf, ee_frame="panda_link8", **panda.load_options)
    q = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6])
    surf = link_surfaces(panda)["panda_link7"]
    p, f, tau = _point_force(panda, q, "panda_link7", surf, np.random.default_rng(3))
    loc = ndob.localize_contact(model, q, tau)
    assert loc.link in JOINT7 and not loc.determined
    assert "not found" in loc.reason and "line of action" in loc.reason
    point, direction = loc.line
    # the true point lies on the line, along the force
    off = p - point
    assert np.linalg.norm(off - (off @ direction) * direction) < 1e-6
    np.testing.assert_allclose(direction, f / np.linalg.norm(f), atol=1e-6)


def test_errors_and_no_contact(panda):
    q = np.zeros(7)
    loc = ndob.localize_contact(panda, q, np.zeros(7) + 1e-3, noise=0.1)
    assert loc.link is None and "stands out" in loc.reason
    with pytest.raises(InputError, match="link"):
        ndob.localize_contact(panda, q, np.ones(7), link="nope")
    with pytest.raises(InputError, match="joint"):
        ndob.localize_contact(panda, q, np.ones(7), joint=9)
    with pytest.raises(ndob.errors.ModelError, match="no URDF"):
        ndob.localize_contact(ndob.paper_arm3(), np.zeros(3), np.ones(3))


def test_detect_localize_writes_the_point_and_force(panda, tmp_path, capsys):
    """A Panda held still, pushed with 15 N at a known point of its hand: `ndob detect
    --localize` finds the point within 3 cm and the force within 20 %."""
    import pandas as pd

    from ndob.cli import main
    from ndob.io import make_log

    q0 = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6])
    surf = link_surfaces(panda)["panda_hand"]
    p, f, tau_c = _point_force(panda, q0, "panda_hand", surf, np.random.default_rng(5))
    f, tau_c = 1.5 * f, 1.5 * tau_c
    t = np.arange(1500) * 0.002
    ramp = np.clip(np.minimum((t - 1.0) / 0.05, (2.2 - t) / 0.05), 0.0, 1.0)
    q = np.tile(q0, (len(t), 1))
    tau = panda.gravity(q0) + ramp[:, None] * tau_c
    tau = tau + 0.005 * np.random.default_rng(1).standard_normal(tau.shape)
    make_log(t, q, tau, dq=np.zeros_like(q)).to_csv(tmp_path / "held.csv", index=False)
    out = tmp_path / "ev.csv"
    rc = main(["detect", str(tmp_path / "held.csv"), "--model", "panda", "--observer", "gmob",
               "--gain", "50", "--threshold", "0.3", "--settle", "0.2", "--localize",
               "--package-dir", str(tmp_path), "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    ev = pd.read_csv(out)
    assert len(ev) == 1 and ev["contact_link"][0] in JOINT7
    assert 1.0 <= ev["t_peak"][0] <= 2.25
    point = ev[["px", "py", "pz"]].to_numpy()[0]
    force = ev[["fx", "fy", "fz"]].to_numpy()[0]
    assert np.linalg.norm(point - p) < 0.03
    assert np.linalg.norm(force - f) < 0.2 * np.linalg.norm(f)
    assert ev["localized"][0] == "point" and ev["residual"][0] < 0.5
    # the wrench at the contact point: the force there, no moment; NaN outside the event
    import json

    th = ndob.DetectionThresholds.constant(0.3, 7, min_duration=0.004)
    (tmp_path / "th.json").write_text(json.dumps({"detection": th.to_dict()}))
    out = tmp_path / "w.csv"
    rc = main(["replay", str(tmp_path / "held.csv"), "--model", "panda", "--observer", "gmob",
               "--gain", "50", "--wrench", "--frame", "contact", "--thresholds",
               str(tmp_path / "th.json"), "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    w = pd.read_csv(out)
    hold = (w["t"] > 1.5) & (w["t"] < 2.1)
    np.testing.assert_allclose(w.loc[hold, ["fx", "fy", "fz"]].median(), f, atol=0.2 * 15)
    assert np.abs(w.loc[hold, ["mx", "my", "mz"]].to_numpy()).max() < 0.5
    assert w.loc[w["t"] < 0.9, "fx"].isna().all() and set(w.loc[hold, "contact_link"]) <= JOINT7


def test_joints_weighted_by_their_noise(panda):
    """Joints 1-4 carry 0.3 N m of error, 5-7 0.01 N m: weighting each joint by 1 / its
    noise puts the points on links 6 and 7 closer than an even weighting of the same
    torques."""
    surfaces = link_surfaces(panda)
    rng = np.random.default_rng(0)
    sig = np.array([0.3, 0.3, 0.3, 0.3, 0.01, 0.01, 0.01])
    even, weighted = [], []
    for link in ("panda_link6", "panda_link7"):
        for _ in range(20):
            q = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6]) + 0.25 * rng.standard_normal(7)
            p, _, tau = _point_force(panda, q, link, surfaces[link], rng)
            tau = tau + sig * rng.standard_normal(7)
            rms = float(np.sqrt(np.mean(sig**2)))
            for noise, out in ((rms, even), (sig, weighted)):
                loc = ndob.localize_contact(panda, q, tau, noise=noise, link=link)
                out.append(np.linalg.norm(loc.point - p))
    assert np.median(weighted) < 0.02, weighted
    assert np.mean(weighted) < 0.8 * np.mean(even), (np.mean(weighted), np.mean(even))


def test_contact_window_averages_the_plateau_after_the_observer_lag():
    """A push seen through a 30 ms observer lag, over an offset and 0.05 N m of noise: the
    window's torque is the plateau's within 3 %, its pose the plateau's mean."""
    from ndob.contact.localize import contact_window

    rng = np.random.default_rng(2)
    t = np.arange(1200) * 1e-3
    push = np.array([1.5, -2.0, 0.8, 1.2, 0.3, 0.1, -0.05])
    on = (t >= 0.5) & (t < 0.85)
    rise = np.where(on, 1.0 - np.exp(-(t - 0.5) / 0.03), 0.0)
    offset = np.array([0.4, -0.3, 0.2, 0.1, 0.0, 0.05, 0.0])
    tau = offset + rise[:, None] * push + 0.05 * rng.standard_normal((len(t), 7))
    q = np.tile(np.linspace(0.0, 0.6, 7), (len(t), 1)) + 1e-3 * t[:, None]
    k, q_fit, tau_fit = contact_window(t, q, tau, 0.51, 0.85)
    assert 0.5 <= t[k] < 0.85
    assert np.linalg.norm(tau_fit - push) < 0.03 * np.linalg.norm(push)
    assert np.all(np.abs(q_fit - q[k]) < 2e-4)
    with pytest.raises(InputError, match="after the last row"):
        contact_window(t, q, tau, 5.0, 6.0)


def test_package_dir_finds_package_meshes(panda, tmp_path):
    """A URDF naming its meshes package://PKG/...: not found, with a note naming the package
    and --package-dir; found with package_dirs, in ROS_PACKAGE_PATH, or in a directory of
    that name above the URDF."""
    import shutil

    from ndob.contact.localize import _resolve

    urdf = tmp_path / "robot" / "urdf" / "panda.urdf"
    urdf.parent.mkdir(parents=True)
    text = open(panda.urdf_path, encoding="utf-8").read()
    share = tmp_path / "share"
    for name in sorted(set(re.findall(r'<collision>.*?filename="([^"]*)"', text, re.S))):
        src = _resolve(name, panda.urdf_path)
        dst = share / "fake_description" / "meshes" / src.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
        text = text.replace(f'"{name}"', f'"package://fake_description/meshes/{src.name}"')
    urdf.write_text(text, encoding="utf-8")
    model = from_urdf(urdf, ee_frame="panda_link8", **panda.load_options)
    missing = link_surfaces(model, 50)["panda_link5"]
    assert len(missing.points) == 0
    assert "'fake_description'" in missing.reason and "--package-dir" in missing.reason
    found = link_surfaces(model, 50, package_dirs=[share])["panda_link5"]
    assert found.reason is None and len(found.points) > 0
    own = link_surfaces(panda, 50)["panda_link5"]
    np.testing.assert_allclose(found.mesh.bounds, own.mesh.bounds, atol=1e-9)
    shutil.move(share / "fake_description", tmp_path / "fake_description")  # above the URDF
    assert link_surfaces(model, 51)["panda_link5"].reason is None  # 51: not the cached 50


def test_no_confident_point_on_the_only_body_with_geometry(panda, tmp_path):
    """Meshes of links 1-7 missing, the hand's present (as on a URDF whose package is not
    installed but whose tool is): a push on link 4, 5 or 6 must not come out as a point on
    the hand, which only wins because the links without geometry cannot be searched."""
    text = open(panda.urdf_path, encoding="utf-8").read()
    text = re.sub(r'filename="[^"]*collision/(link\d)\.stl"', r'filename="package://nowhere/\1.stl"',
                  text)  # fmt: skip
    urdf = tmp_path / "panda_hand_only.urdf"
    urdf.write_text(text, encoding="utf-8")
    model = from_urdf(urdf, ee_frame="panda_link8", **panda.load_options)
    surf = link_surfaces(model)
    assert len(surf["panda_hand"].points) and not len(surf["panda_link5"].points)
    truth = link_surfaces(panda)
    rng = np.random.default_rng(7)
    wrong, named, total, reasons = 0, 0, 0, []
    for _ in range(4):
        q = np.array([0.3, -0.5, 0.4, -2.1, 0.2, 1.7, 0.6]) + 0.25 * rng.standard_normal(7)
        q = np.clip(q, panda.q_min + 0.05, panda.q_max - 0.05)
        for link in ("panda_link4", "panda_link5", "panda_link6"):
            p, f, tau = _point_force(panda, q, link, truth[link], rng)
            tau = 3.0 * tau + 0.3 * rng.standard_normal(7)
            joint = truth[link].joint
            loc = ndob.localize_contact(model, q, tau, joint=joint, noise=0.3)
            total += 1
            wrong += bool(loc.determined or np.isfinite(loc.point).any())
            named += loc.link == link
            reasons.append(loc.reason or "")
    assert wrong == 0, (wrong, total)
    assert all("not found" in r for r in reasons), reasons
    assert named >= 0.75 * total, (named, total)
