"""Everything that reads or writes Blender data: the inputs read into arrays, the Action written from
them, the demo scene, the demo walks retargeted onto another rig, and the preview render."""
