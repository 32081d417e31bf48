"""The maths of the pipeline's stages, on numpy arrays (and mathutils' BVH and KD trees for the terrain); nothing here
imports bpy."""
