"""PyBullet twin of vapo's tabletop scene, for measuring `vapo bench sim` against PyBullet.

    python bench/pybullet_reference.py [--seconds 24]
        prints one JSON line {"physics_steps_per_s": ..., "render_static_ms": ...,
        "render_gripper_ms": ..., ...} with the keys of `vapo bench sim --json`.

The scene follows vapo's tabletop (crates/vapo-sim): pybullet_data's Franka Panda
(`franka_panda/panda.urdf`) on a fixed base at the origin, standing on a 1.4 x 1.5 x 0.06 m
table box whose top is z = 0, five small objects at fixed slots in vapo's object region,
gravity, 240 Hz, PyBullet's default solver (50 iterations) and its default of never letting
bodies sleep, DIRECT mode. The arm holds vapo's home posture under joint position control
(forces from the URDF's effort limits), fingers open. Objects settle for 2 s (480 steps)
before anything is timed, as in vapo. The scene is built twice: with five boxes made by
createMultiBody (PyBullet's cheapest objects; `physics_steps_per_s` and the renders) and with
the mesh objects `random_urdfs/000`-`004` of pybullet_data (10-13 cm convex hulls of 140-250
vertices, the objects of PyBullet's own grasping benchmark; `physics_steps_per_s_mesh_objects`).

Cameras are vapo's defaults: the static camera (200x200, 45 degree vertical field of view, eye
(0.53, 0.63, 0.97) looking at (0.53, -0.15, -0.14)) and the gripper camera (64x64, 75 degrees,
11 cm behind and 6 cm beside the TCP, aimed 2 cm past the fingertips, at the home posture),
both rendered with ER_TINY_RENDERER, RGB + depth + segmentation, near 0.01 m and far 5 m.

Each figure is the mean over as many calls as fit in its share of --seconds, after one warm-up
call. Run it with the python of the venv made by scripts/setup, e.g.
~/.cache/vapo/torch-2.15.0/bin/python, after `pip install pybullet==3.2.7 numpy` there
(the pybullet wheel needs numpy at import).
"""

import argparse
import json
import math
import sys
import time

try:
    import numpy
    import pybullet
    import pybullet_data
except ImportError as error:
    sys.exit(
        f"pybullet_reference.py: cannot import pybullet ({error}).\n"
        f"Install it into this python ({sys.executable}) with:\n"
        f"    {sys.executable} -m pip install pybullet==3.2.7 numpy"
    )

PHYSICS_HZ = 240
SETTLE_STEPS = 480
# vapo_sim::robot::kinematics::HOME_Q, the top-down home posture.
HOME_Q = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
FINGER_OPEN = 0.04
GRASP_TARGET_LINK = 11
# vapo_sim::world::TABLE_HALF_EXTENTS and TABLE_CENTRE_X.
TABLE_HALF_EXTENTS = (0.7, 0.75, 0.03)
TABLE_CENTRE_X = 0.45
# Box objects (half extents, m), 0.1 kg each: PyBullet's cheapest graspable objects.
BOX_HALF_EXTENTS = (
    (0.02, 0.05, 0.02),
    (0.025, 0.025, 0.04),
    (0.015, 0.06, 0.015),
    (0.03, 0.03, 0.025),
    (0.02, 0.04, 0.03),
)
BOX_MASS = 0.1
BOX_COLORS = (
    (0.8, 0.2, 0.2, 1),
    (0.9, 0.75, 0.1, 1),
    (0.2, 0.35, 0.75, 1),
    (0.3, 0.6, 0.3, 1),
    (0.7, 0.5, 0.3, 1),
)
# Mesh objects: single convex hulls of 140-250 vertices, as PyBullet's grasping benchmark uses.
MESH_URDFS = tuple(f"random_urdfs/{i:03d}/{i:03d}.urdf" for i in range(5))
# Fixed, non-overlapping slots inside vapo's object region x [0.35, 0.65], y [-0.25, 0.25].
OBJECT_SLOTS = ((0.38, -0.18), (0.38, 0.05), (0.52, -0.05), (0.62, 0.18), (0.62, -0.20))
# Objects are dropped from centres this high, clear of the table (largest half size 6.5 cm).
OBJECT_DROP_HEIGHT = 0.08
NEAR, FAR = 0.01, 5.0
STATIC_CAMERA = dict(
    size=200, fov_y_deg=45.0, eye=(0.53, 0.63, 0.97), target=(0.53, -0.15, -0.14), up=(0, 0, 1)
)
# Gripper camera pose in the TCP frame (vapo's GripperCameraConfig defaults).
GRIPPER_CAMERA = dict(
    size=64, fov_y_deg=75.0, eye=(-0.06, 0.0, -0.11), target=(0.0, 0.0, 0.02), up=(0, 0, -1)
)
# Shares of --seconds given to each measurement.
SHARES = dict(physics_boxes=0.3, physics_meshes=0.3, render_static=0.25, render_gripper=0.15)


def load_boxes(client):
    """Five boxes of BOX_HALF_EXTENTS, one per slot."""
    for half_extents, color, (x, y) in zip(BOX_HALF_EXTENTS, BOX_COLORS, OBJECT_SLOTS):
        shape = dict(halfExtents=half_extents, physicsClientId=client)
        pybullet.createMultiBody(
            baseMass=BOX_MASS,
            baseCollisionShapeIndex=pybullet.createCollisionShape(pybullet.GEOM_BOX, **shape),
            baseVisualShapeIndex=pybullet.createVisualShape(
                pybullet.GEOM_BOX, rgbaColor=color, **shape
            ),
            basePosition=(x, y, OBJECT_DROP_HEIGHT),
            physicsClientId=client,
        )


def load_meshes(client):
    """Five of pybullet_data's random mesh objects, one per slot."""
    for urdf, (x, y) in zip(MESH_URDFS, OBJECT_SLOTS):
        pybullet.loadURDF(urdf, (x, y, OBJECT_DROP_HEIGHT), physicsClientId=client)


OBJECT_LOADERS = dict(boxes=load_boxes, meshes=load_meshes)


def build_scene(client, objects):
    """Loads the table, the robot and `objects` ("boxes" or "meshes") and settles them.
    Returns the Panda's id."""
    pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    pybullet.setGravity(0, 0, -9.81, physicsClientId=client)
    pybullet.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=client)
    table_shape = dict(halfExtents=TABLE_HALF_EXTENTS, physicsClientId=client)
    pybullet.createMultiBody(
        baseMass=0,
        baseCollisionShapeIndex=pybullet.createCollisionShape(pybullet.GEOM_BOX, **table_shape),
        baseVisualShapeIndex=pybullet.createVisualShape(
            pybullet.GEOM_BOX, rgbaColor=(0.6, 0.45, 0.3, 1), **table_shape
        ),
        basePosition=(TABLE_CENTRE_X, 0, -TABLE_HALF_EXTENTS[2]),
        physicsClientId=client,
    )
    panda = pybullet.loadURDF("franka_panda/panda.urdf", useFixedBase=True, physicsClientId=client)
    for joint, angle in zip(ARM_JOINTS, HOME_Q):
        pybullet.resetJointState(panda, joint, angle, physicsClientId=client)
    for joint in FINGER_JOINTS:
        pybullet.resetJointState(panda, joint, FINGER_OPEN, physicsClientId=client)
    joints = ARM_JOINTS + FINGER_JOINTS
    max_forces = [pybullet.getJointInfo(panda, j, physicsClientId=client)[10] for j in joints]
    pybullet.setJointMotorControlArray(
        panda,
        joints,
        pybullet.POSITION_CONTROL,
        targetPositions=HOME_Q + (FINGER_OPEN,) * len(FINGER_JOINTS),
        forces=max_forces,
        physicsClientId=client,
    )
    OBJECT_LOADERS[objects](client)
    for _ in range(SETTLE_STEPS):
        pybullet.stepSimulation(physicsClientId=client)
    return panda


def tcp_pose(client, panda):
    """World position and 3x3 rotation (row-major tuple) of the Panda's grasp target link."""
    position, orientation = pybullet.getLinkState(
        panda, GRASP_TARGET_LINK, computeForwardKinematics=True, physicsClientId=client
    )[4:6]
    return position, pybullet.getMatrixFromQuaternion(orientation)


def camera_matrices(size, fov_y_deg, eye, target, up, client):
    """getCameraImage's size and matrices for a square look-at camera."""
    view = pybullet.computeViewMatrix(eye, target, up, physicsClientId=client)
    projection = pybullet.computeProjectionMatrixFOV(
        fov_y_deg, 1.0, NEAR, FAR, physicsClientId=client
    )
    return dict(width=size, height=size, viewMatrix=view, projectionMatrix=projection)


def gripper_camera_matrices(client, panda):
    """GRIPPER_CAMERA, whose look-at is given in the TCP frame, at the Panda's current pose."""
    position, rotation = tcp_pose(client, panda)

    def rotate(local):
        return tuple(sum(rotation[3 * i + k] * local[k] for k in range(3)) for i in range(3))

    def to_world(local):
        return tuple(p + r for p, r in zip(position, rotate(local)))

    camera = dict(GRIPPER_CAMERA)
    camera.update(
        eye=to_world(camera["eye"]), target=to_world(camera["target"]), up=rotate(camera["up"])
    )
    return camera_matrices(client=client, **camera)


def render(client, camera):
    """RGB, depth and segmentation, as vapo renders them."""
    return pybullet.getCameraImage(
        renderer=pybullet.ER_TINY_RENDERER, physicsClientId=client, **camera
    )


def mean_rate(seconds, call):
    """Calls per second of `call` over the calls that fit in `seconds` (after one warm-up)."""
    call()
    count = 0
    start = time.perf_counter()
    while True:
        call()
        count += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return count / elapsed


def pixels_of(segmentation, body):
    """Pixels showing `body` (getCameraImage's segmentation holds body ids by default)."""
    return int(numpy.count_nonzero(numpy.asarray(segmentation) == body))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--seconds",
        type=float,
        default=24.0,
        help="total time spent on the timed loops (scene building adds about 1 s)",
    )
    args = parser.parse_args()
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        parser.error(f"--seconds must be a positive number, got {args.seconds}")

    mesh_client = pybullet.connect(pybullet.DIRECT)
    build_scene(mesh_client, "meshes")
    mesh_physics_rate = mean_rate(
        args.seconds * SHARES["physics_meshes"],
        lambda: pybullet.stepSimulation(physicsClientId=mesh_client),
    )
    pybullet.disconnect(mesh_client)

    client = pybullet.connect(pybullet.DIRECT)
    panda = build_scene(client, "boxes")
    physics_rate = mean_rate(
        args.seconds * SHARES["physics_boxes"],
        lambda: pybullet.stepSimulation(physicsClientId=client),
    )
    static_camera = camera_matrices(client=client, **STATIC_CAMERA)
    gripper_camera = gripper_camera_matrices(client, panda)
    static_rate = mean_rate(
        args.seconds * SHARES["render_static"], lambda: render(client, static_camera)
    )
    gripper_rate = mean_rate(
        args.seconds * SHARES["render_gripper"], lambda: render(client, gripper_camera)
    )
    robot_pixels = pixels_of(render(client, static_camera)[4], panda)
    arm_error = max(
        abs(pybullet.getJointState(panda, j, physicsClientId=client)[0] - q)
        for j, q in zip(ARM_JOINTS, HOME_Q)
    )
    solver_iterations = pybullet.getPhysicsEngineParameters(physicsClientId=client)[
        "numSolverIterations"
    ]
    pybullet.disconnect(client)
    summary = dict(
        physics_steps_per_s=physics_rate,
        physics_steps_per_s_mesh_objects=mesh_physics_rate,
        render_static_ms=1000.0 / static_rate,
        render_gripper_ms=1000.0 / gripper_rate,
        render_static_robot_pixels=robot_pixels,
        arm_max_joint_error_rad=arm_error,
        solver_iterations=solver_iterations,
        seconds=args.seconds,
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
