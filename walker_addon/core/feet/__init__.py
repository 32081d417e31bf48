"""Beyond the paper: planted feet locked in the world, aligned to the surface, reached by leg IK,
and a damped body height that follows the lowest planted foot. All frames at once.

Space conventions: `world` points are in the scene; `body` is the per-frame object transform
(route position, heading, body height) times the rig's upright tilt and scale; the armature-space
matrices are what forward kinematics gives. Feet are indexed 0 (left) and 1 (right); contact points
2j (heel) and 2j + 1 (toe) belong to foot j.
"""
