"""Run inside Blender: `blender -b --python blender_eval.py -- FILE.glb NUMPY_SITE OUT.npz FPS
MOTION:FRAME ...`. Imports the glTF with Blender's own importer, plays each requested
animation at the requested keyframe and saves the evaluated mesh's world vertices (Blender
coordinates, +Z up) as arrays "MOTION:FRAME" in OUT.npz."""

import sys

argv = sys.argv[sys.argv.index("--") + 1:]
path, numpy_site, out, fps = argv[0], argv[1], argv[2], float(argv[3])
requests = argv[4:]
sys.path.append(numpy_site)  # Debian's blender has no numpy; its glTF importer needs one

import numpy as np  # noqa: E402

np.bool = bool  # Blender 3.4's glTF importer still uses the alias numpy removed

import bpy  # noqa: E402

bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
# keyframe i (time i / fps) lands on Blender frame i when the scene runs at the capture rate
scene.render.fps = max(1, round(fps))
scene.render.fps_base = scene.render.fps / fps
bpy.ops.import_scene.gltf(filepath=path)

# Blender 3.4's importer widens a shape key's slider range from the first keyframe only
# (min(coords[1:2]) in gltf2_blender_animation_weight.py) and then clamps every value to it;
# the export keeps morph weights in [-1, 1], so open the sliders to that range
for o in bpy.data.objects:
    if o.type == "MESH" and o.data.shape_keys:
        for kb in o.data.shape_keys.key_blocks:
            kb.slider_min, kb.slider_max = -1.0, 1.0

animated = [o for o in bpy.data.objects if o.animation_data]
animated += [o.data.shape_keys for o in bpy.data.objects
             if o.type == "MESH" and o.data.shape_keys and o.data.shape_keys.animation_data]
(mesh,) = [o for o in bpy.data.objects if o.type == "MESH"]
result = {}
for req in requests:
    motion, frame = req.rsplit(":", 1)
    for idb in animated:
        ad = idb.animation_data
        ad.action = None
        for track in ad.nla_tracks:
            track.mute = True
            if track.name == motion:
                ad.action = track.strips[0].action
    scene.frame_set(int(frame))
    dg = bpy.context.evaluated_depsgraph_get()
    ev = mesh.evaluated_get(dg)
    m = ev.to_mesh()
    co = np.empty(len(m.vertices) * 3)
    m.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    M = np.array(ev.matrix_world)
    result[req] = co @ M[:3, :3].T + M[:3, 3]
    ev.to_mesh_clear()
np.savez(out, **result)
print("BLENDER_EVAL_OK", len(result))
