"""BVH from an independent writer: Blender builds an armature (a branching tree, connected
and loose bones, several rotation orders, a moving root), animates it, exports it with its
own BVH exporter (`bpy.ops.export_anim.bvh`) and records its own pose-bone heads and tails;
our reader's forward kinematics must put every joint where Blender does."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dynsurf.rig.motion_files import read_motion
from dynsurf.rig.skeleton import forward_kinematics

pytestmark = pytest.mark.slow

BLENDER = shutil.which("blender")

SCRIPT = r'''
import json, math, random, sys
import bpy
from mathutils import Vector

out = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = 24
arm = bpy.data.armatures.new("rig")
obj = bpy.data.objects.new("rig", arm)
scene.collection.objects.link(obj)
bpy.context.view_layer.objects.active = obj
bpy.ops.object.mode_set(mode="EDIT")
# name, parent, head, tail, connected
bones = [
    ("hips", None, (0, 0, 1.0), (0, 0, 1.2), False),
    ("spine", "hips", (0, 0, 1.2), (0, 0.05, 1.6), True),
    ("head", "spine", (0, 0.05, 1.6), (0, 0.05, 1.85), True),
    ("arm.L", "spine", (0.2, 0, 1.5), (0.5, 0, 1.45), False),
    ("forearm.L", "arm.L", (0.5, 0, 1.45), (0.75, -0.05, 1.4), True),
    ("thigh.L", "hips", (0.1, 0, 0.95), (0.12, 0.02, 0.5), False),
    ("shin.L", "thigh.L", (0.12, 0.02, 0.5), (0.12, 0, 0.08), True),
    ("thigh.R", "hips", (-0.1, 0, 0.95), (-0.12, 0.02, 0.5), False),
]
for name, parent, head, tail, conn in bones:
    b = arm.edit_bones.new(name)
    b.head, b.tail = head, tail
    if parent:
        b.parent = arm.edit_bones[parent]
        b.use_connect = conn
bpy.ops.object.mode_set(mode="POSE")
random.seed(3)
orders = ["XYZ", "ZXY", "YZX", "XZY", "ZYX", "YXZ", "XYZ", "ZXY"]
for pb, order in zip(obj.pose.bones, orders):
    pb.rotation_mode = order
frames = 6
for f in range(1, frames + 1):
    scene.frame_set(f)
    for pb in obj.pose.bones:
        pb.rotation_euler = [random.uniform(-0.9, 0.9) for _ in range(3)]
        pb.keyframe_insert("rotation_euler", frame=f)
    hips = obj.pose.bones["hips"]
    hips.location = (0.1 * f, -0.05 * f, 0.02 * f)
    hips.keyframe_insert("location", frame=f)
bpy.ops.object.mode_set(mode="OBJECT")
bpy.ops.export_anim.bvh(filepath=out + "/blender.bvh", frame_start=1, frame_end=frames,
                        rotate_mode="NATIVE")
heads = {}
for f in range(1, frames + 1):
    scene.frame_set(f)
    heads[f] = {pb.name: [list(obj.matrix_world @ pb.head), list(obj.matrix_world @ pb.tail)]
                for pb in obj.pose.bones}
json.dump({"frames": frames, "heads": heads, "leaves": [b.name for b in arm.bones
                                                       if not b.children]},
          open(out + "/heads.json", "w"))
print("BVH_EXPORT_OK")
'''


@pytest.mark.skipif(BLENDER is None, reason="blender is not installed (scripts/test.sh "
                    "installs Debian's blender)")
def test_blender_exported_bvh_reads_to_blenders_own_joint_positions(tmp_path: Path) -> None:
    script = tmp_path / "export.py"
    script.write_text(SCRIPT)
    run = subprocess.run([str(BLENDER), "-b", "--factory-startup", "--python", str(script),
                          "--", str(tmp_path)], capture_output=True, text=True, timeout=240)
    assert "BVH_EXPORT_OK" in run.stdout, run.stdout[-2000:] + run.stderr[-2000:]
    truth = json.loads((tmp_path / "heads.json").read_text())
    clip = read_motion(tmp_path / "blender.bvh")
    assert clip.num_frames == truth["frames"]
    assert clip.fps == pytest.approx(24.0, rel=1e-4)
    sk = clip.skeleton
    _, pos = forward_kinematics(sk, clip.poses)  # (T, J, 3) in the file's axes (Blender's)
    checked = 0
    for t in range(clip.num_frames):
        bones = truth["heads"][str(t + 1)]
        for name, (head, tail) in bones.items():
            np.testing.assert_allclose(pos[t, sk.index(name)], head, atol=2e-4,
                                       err_msg=f"frame {t}, head of {name}")
            checked += 1
            if name in truth["leaves"]:  # Blender writes a leaf's tail as its End Site
                np.testing.assert_allclose(pos[t, sk.index(f"{name}_end")], tail, atol=2e-4,
                                           err_msg=f"frame {t}, tail of {name}")
    assert checked == clip.num_frames * 8
    # the motion moves (the comparison above is not of a still pose)
    assert np.ptp(pos[:, sk.index("forearm.L")], axis=0).max() > 0.1
