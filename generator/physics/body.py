"""The standardised player's body as MJCF written by code: an upper body on force-limited virtual legs.

Coordinates are the recordings' own (x to the side, y up, z forward, metres; gravity along −y), so poses go
in and out without a change of frame. Read as a right-handed frame they show the player's mirror image;
the body is left–right symmetric and every rotation is a proper rotation, so distances, speeds, forces and
the TorchSaber score are those of the unmirrored play. The "left" arm hangs at x < 0, as the left
controller does in the recordings.

Why virtual legs: a free-standing humanoid driven by IK position servos falls within about a second (it
needs a learned balance controller, which is why PHC uses RL; measured in a MuJoCo prototype, below). Here the pelvis
sits on three slides and three hinges whose actuators stand in for the legs: the vertical one pushes up
(force in [0, 1500] N) but cannot pull the body down faster than gravity, the horizontal ones are bounded
(±500 N) and so is the tilt and turn torque (±200 N·m). Those limits, not a weld, decide how fast the body
can duck, lean and step.

Segment lengths and masses are fractions of height H and body mass M from Winter, "Biomechanics and Motor
Control of Human Movement" (4th ed., 2009), Fig. 4.1 and Table 4.1; M = BMI·H². H defaults to the standardised
height 1.5044 m (``generator/replay/normalise.py``: a recording is scaled so its player is that tall); the
headset sits at eye height 0.936 H (1.408 m there; normalised world and BSOR plays' median head heights are
1.33–1.42 m). The tracker builds the body at each play's own height (``track.track_play`` says why).
Joint ranges are the American Academy of Orthopaedic Surgeons' averages ("Joint Motion: Method of Measuring
and Recording", 1965). Gains and force limits come from the prototype measured on this machine
(the prototype); its notes say the force limits are judgement, not measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from generator.replay.normalise import TARGET_HEIGHT
from generator.torchsaber.saber import BLADE_LENGTH

H = TARGET_HEIGHT
BMI = 22.0  # kg/m², inside the WHO adult normal range 18.5–24.9
# What the hand holds: the controller, a 0.15 kg mass at the grip (the prototype's saber mass, put where the
# device is), and the blade, which the game draws and nothing carries, so it has no mass. A 0.15 kg blade along
# its 1 m put 0.06 kg·m² on the wrist, about 100 times the controller's: the body then lost 0.34 of a real
# ExpertPlus replay's 0.984, and loses 0.07 now (benchmarks/RESULTS.md, "World version 6 and a massless blade").
CONTROLLER_MASS = 0.15  # kg
CONTROLLER_RADIUS = 0.03  # m, a sphere about the grip: a controller's handle is about 6 cm across

# Winter (2009) Fig. 4.1: heights and lengths as fractions of H.
EYE, SHOULDER, HIP = 0.936, 0.818, 0.530
SHOULDER_WIDTH, HIP_WIDTH = 0.259, 0.191
UPPER_ARM, FOREARM, HAND = 0.186, 0.146, 0.108
LUMBAR = 0.630  # L4/L5 at the iliac crest, between hip (0.530) and elbow height (0.630) in Fig. 4.1
HAND_COM = 0.506  # Winter Table 4.1: hand centre of mass from the wrist, share of hand length
# The controller in the hand (degrees): the blade tilts from the thumb towards the fingers, then turns about
# the hand's long axis towards −x, the same way in both hands — the game's two controller frames are not
# mirror images, and a mirrored turn fitted one hand and failed the other. Fitted by IK residuals (60 frames
# each, 40 iterations): blade error on 4 BSOR replays 15/13° at (90, 0) → 10/9° at (90, −50); on 8 world plays
# 36/48° → 28/16°; tilts of 0–120 and turns of 0 to −65 were tried.
GRIP = (90.0, -50.0)
HEADSET_FORWARD = 0.09  # m, eyes ahead of the neck axis: about half a 0.19 m head length (glabella–back)
# Winter (2009) Table 4.1: segment masses as fractions of M; the legs (0.322 M) are the virtual legs.
MASS = {"pelvis": 0.142, "torso": 0.216 + 0.139, "head": 0.081, "upper_arm": 0.028, "forearm": 0.016, "hand": 0.006}


@dataclass(frozen=True)
class Servo:
    """A joint's position servo: stiffness kp, damping kv (implicit), force range (N or N·m), joint range."""

    kp: float
    kv: float
    force: tuple[float, float]
    range: tuple[float, float]  # degrees for hinges, metres for slides


def _deg(lo: float, hi: float) -> tuple[float, float]:
    return (float(lo), float(hi))


# Gains: the prototype's "gains that worked"; neck: not measured there, set between wrist and shoulder so
# √(kp/I)·dt stays below 0.15 for the head's ≈ 0.03 kg·m² about C7. Force limits: the prototype's.
ROOT_SLIDE = {
    "x": Servo(2e4, 2e3, (-500, 500), (-1.0, 1.0)),
    "y": Servo(2e4, 2e3, (0, 1500), (-0.6, 0.15)),  # crouch to the knees … rise on the toes
    "z": Servo(2e4, 2e3, (-500, 500), (-1.0, 1.0)),
}
ROOT_HINGE = {
    "pitch": Servo(3e3, 3e2, (-200, 200), _deg(-30, 60)),
    "yaw": Servo(3e3, 3e2, (-200, 200), _deg(-90, 90)),
    "roll": Servo(3e3, 3e2, (-200, 200), _deg(-30, 30)),
}
SPINE = {
    "flex": Servo(1500, 150, (-150, 150), _deg(-25, 80)),  # AAOS thoracolumbar: flex 80, ext 25
    "bend": Servo(1500, 150, (-150, 150), _deg(-35, 35)),  # lateral bend 35
    "rot": Servo(1500, 150, (-150, 150), _deg(-45, 45)),
}  # rotation 45
NECK = {
    "flex": Servo(150, 10, (-25, 25), _deg(-45, 45)),  # AAOS cervical: flex 45, ext 45
    "bend": Servo(150, 10, (-25, 25), _deg(-45, 45)),  # lateral bend 45
    "rot": Servo(150, 10, (-25, 25), _deg(-60, 60)),
}  # rotation 60
SHOULDER_S = {
    "flex": Servo(500, 40, (-80, 80), _deg(-60, 180)),  # AAOS: flexion 180, extension 60
    "abd": Servo(500, 40, (-80, 80), _deg(-30, 180)),  # abduction 180, adduction 30
    "rot": Servo(500, 40, (-80, 80), _deg(-90, 70)),
}  # external 90, internal 70
ELBOW = Servo(300, 25, (-60, 60), _deg(0, 150))  # AAOS: flexion 150
WRIST = {
    "pro": Servo(60, 4, (-12, 12), _deg(-80, 80)),  # AAOS: pronation 80, supination 80
    "flex": Servo(60, 4, (-12, 12), _deg(-70, 80)),  # flexion 80, extension 70
    "dev": Servo(60, 4, (-12, 12), _deg(-30, 20)),
}  # radial 20, ulnar 30

STABLE_KP_DT = 0.25  # √(kp/I)·dt bound for an explicit spring, well inside the stable 2 of explicit Euler
SITES = ("headset", "left_controller", "right_controller")  # the order of the Recording's devices


def _joint(name: str, kind: str, axis, s: Servo, timestep: float) -> str:
    ax = " ".join(f"{a:g}" for a in axis)
    return (
        f'<joint name="{name}" type="{kind}" axis="{ax}" range="{s.range[0]:g} {s.range[1]:g}" '
        f'armature="{armature(s, timestep):.6g}"/>'
    )


def armature(s: Servo, timestep: float) -> float:
    """Rotor-like inertia added to a joint so that √(kp / I)·dt ≤ STABLE_KP_DT however light the link (kp is
    integrated explicitly even under implicitfast: MuJoCo's docs on implicitfast, google-deepmind/mujoco#3443). A
    saber along the fingers gives the wrist's pronation axis ≈ 1e-4 kg·m², which made 60 N·m/rad diverge at 1/480 s."""
    return s.kp * (timestep / STABLE_KP_DT) ** 2


def _capsule(a, b, r: float, mass: float) -> str:
    ft = " ".join(f"{v:.5f}" for v in (*a, *b))
    return f'<geom type="capsule" fromto="{ft}" size="{r:g}" mass="{mass:.5f}"/>'


def _arm(side: str, sigma: int, grip: tuple[float, float], h: float, dt: float) -> str:
    """One arm at x = σ·shoulder half-width: shoulder (flexion, abduction, rotation), elbow, wrist
    (pronation, flexion, deviation), the controller site at the hand's centre of mass turned by ``grip``, the
    saber along the site's +z."""
    ua, fa, hd = UPPER_ARM * h, FOREARM * h, HAND * h
    mass = BMI * h * h
    hold = HAND_COM * hd
    sh = SHOULDER_S
    tilt, lean = grip
    t, s = math.radians(tilt), math.radians(lean)
    tip = [BLADE_LENGTH * v for v in (math.sin(s), -math.cos(s) * math.sin(t), math.cos(s) * math.cos(t))]
    return f"""
      <body name="{side}_upper_arm" pos="{sigma * SHOULDER_WIDTH * h / 2:.5f} {(SHOULDER - LUMBAR) * h:.5f} 0">
        {_joint(f"{side}_shoulder_flex", "hinge", (-1, 0, 0), sh["flex"], dt)}
        {_joint(f"{side}_shoulder_abd", "hinge", (0, 0, sigma), sh["abd"], dt)}
        {_joint(f"{side}_shoulder_rot", "hinge", (0, -sigma, 0), sh["rot"], dt)}
        {_capsule((0, 0, 0), (0, -ua, 0), 0.045, MASS["upper_arm"] * mass)}
        <body name="{side}_forearm" pos="0 {-ua:.5f} 0">
          {_joint(f"{side}_elbow", "hinge", (-1, 0, 0), ELBOW, dt)}
          {_capsule((0, 0, 0), (0, -fa, 0), 0.035, MASS["forearm"] * mass)}
          <body name="{side}_hand" pos="0 {-fa:.5f} 0">
            {_joint(f"{side}_wrist_pro", "hinge", (0, -sigma, 0), WRIST["pro"], dt)}
            {_joint(f"{side}_wrist_flex", "hinge", (0, 0, -sigma), WRIST["flex"], dt)}
            {_joint(f"{side}_wrist_dev", "hinge", (-1, 0, 0), WRIST["dev"], dt)}
            <geom type="box" pos="0 {-hd / 2:.5f} 0" size="0.015 {hd / 2:.5f} 0.04" mass="{MASS["hand"] * mass:.5f}"/>
            <site name="{side}_controller" pos="0 {-hold:.5f} 0" euler="{tilt:g} {lean:g} 0"/>
            <geom type="sphere" pos="0 {-hold:.5f} 0" size="{CONTROLLER_RADIUS:g}" mass="{CONTROLLER_MASS:g}"/>
            <geom type="capsule" fromto="0 {-hold:.5f} 0 {tip[0]:.5f} {tip[1] - hold:.5f} {tip[2]:.5f}" size="0.012"
                  mass="0"/>
          </body>
        </body>
      </body>"""


def _group(prefix: str, servos: dict, axes: dict, dt: float) -> str:
    return "\n".join(_joint(f"{prefix}_{k}", "hinge", axes[k], s, dt) for k, s in servos.items())


def arm_length(height: float = H) -> float:
    """Shoulder to controller with the arm straight, m: upper arm + forearm + the hand to its centre of mass."""
    return (UPPER_ARM + FOREARM + HAND_COM * HAND) * float(height)


def servos() -> dict[str, Servo]:
    """Every joint's servo by joint name, in the model's joint order."""
    out = {f"root_{k}": s for k, s in ROOT_SLIDE.items()}
    out.update({f"root_{k}": s for k, s in ROOT_HINGE.items()})
    out.update({f"spine_{k}": s for k, s in SPINE.items()})
    out.update({f"neck_{k}": s for k, s in NECK.items()})
    for side in ("left", "right"):
        out.update({f"{side}_shoulder_{k}": s for k, s in SHOULDER_S.items()})
        out[f"{side}_elbow"] = ELBOW
        out.update({f"{side}_wrist_{k}": s for k, s in WRIST.items()})
    return out


def _actuators() -> str:
    """A position servo per joint as a general actuator, force = kp·ctrl − kp·q − kv·q̇ clamped to the force
    range; ctrl is left unclamped so the tracker can add a feed-forward (ctrl = target + τ_ff / kp)."""
    rows = []
    for name, s in servos().items():
        rows.append(
            f'<general name="{name}" joint="{name}" gainprm="{s.kp:g}" biastype="affine" '
            f'biasprm="0 {-s.kp:g} {-s.kv:g}" forcelimited="true" '
            f'forcerange="{s.force[0]:g} {s.force[1]:g}"/>'
        )
    return "\n    ".join(rows)


def body_xml(height: float = H, timestep: float = 1.0 / 480, grip: tuple[float, float] = GRIP) -> str:
    """The MJCF of the standardised player (no contacts: the sabers and limbs pass through each other and
    the floor is the virtual legs' slide range)."""
    h, mass, dt = float(height), BMI * float(height) ** 2, float(timestep)
    axes = {"flex": (1, 0, 0), "bend": (0, 0, 1), "rot": (0, 1, 0)}
    torso_top = (SHOULDER - LUMBAR) * h
    return f"""<mujoco model="psp-player">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{dt:.8f}" gravity="0 -9.81 0" integrator="implicitfast"/>
  <default><geom contype="0" conaffinity="0" density="0"/></default>
  <worldbody>
    <body name="pelvis" pos="0 {HIP * h:.5f} 0">
      {_joint("root_x", "slide", (1, 0, 0), ROOT_SLIDE["x"], dt)}
      {_joint("root_y", "slide", (0, 1, 0), ROOT_SLIDE["y"], dt)}
      {_joint("root_z", "slide", (0, 0, 1), ROOT_SLIDE["z"], dt)}
      {_joint("root_pitch", "hinge", (1, 0, 0), ROOT_HINGE["pitch"], dt)}
      {_joint("root_yaw", "hinge", (0, 1, 0), ROOT_HINGE["yaw"], dt)}
      {_joint("root_roll", "hinge", (0, 0, 1), ROOT_HINGE["roll"], dt)}
      <geom type="capsule" fromto="{-HIP_WIDTH * h / 2:.5f} 0 0 {HIP_WIDTH * h / 2:.5f} 0 0" size="0.09"
            mass="{MASS["pelvis"] * mass:.5f}"/>
      <body name="torso" pos="0 {(LUMBAR - HIP) * h:.5f} 0">
        {_group("spine", SPINE, axes, dt)}
        <geom type="capsule" fromto="0 0.05 0 0 {torso_top - 0.05:.5f} 0" size="0.12"
              mass="{MASS["torso"] * mass:.5f}"/>
        <body name="head" pos="0 {torso_top:.5f} 0">
          {_group("neck", NECK, axes, dt)}
          <geom type="sphere" pos="0 {(EYE - SHOULDER) * h:.5f} 0.02" size="0.095" mass="{MASS["head"] * mass:.5f}"/>
          <site name="headset" pos="0 {(EYE - SHOULDER) * h:.5f} {HEADSET_FORWARD:g}"/>
        </body>
        {_arm("left", -1, grip, h, dt)}
        {_arm("right", 1, grip, h, dt)}
      </body>
    </body>
  </worldbody>
  <actuator>
    {_actuators()}
  </actuator>
</mujoco>"""


def build_model(height: float = H, timestep: float = 1.0 / 480, grip: tuple[float, float] = GRIP):
    """The compiled MjModel of :func:`body_xml` (one actuator per joint, in joint order)."""
    import mujoco  # lazy: a heavy native library that only tracking needs (the world reads body.py's constants)

    model = mujoco.MjModel.from_xml_string(body_xml(height, timestep, grip))
    assert model.nu == model.njnt == model.nv, "one servo per single-DoF joint"
    return model
