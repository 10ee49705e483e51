"""The bottles of chapter 2 as parameter sets, and the URDF text that builds each one.

Every bottle is a fixed body with a cap chain, so the lock is a mechanism the gripper has to
work, not a flag:

- ``twist`` (revolute, about the bottle axis): the threaded (inner) cap unscrewing.
- ``lift`` (prismatic, up): held by the thread until the cap has turned ``unscrew_angle``; then
  the cap can be pulled off. Success = the lift joint rises past ``off_height``.
- ``press`` (prismatic, down) and ``ratchet`` (revolute): the outer shell of a push-and-turn cap
  on the inner cap. On every other cap both are fixed joints: a one-piece cap is rigid, it
  neither yields under the palm nor turns on its own.
- the shell (``cap``) carries the collision shape the fingers and palm touch; pinch-twist caps
  add two ``tab`` joints (prismatic, radially inward) on springs at ``tab_angle``.

The push-and-turn cap follows the two-piece "press and twist" closure of US 3,857,505 as
described in CA 1253117 / US 4,527,701, "Tamper indicating child resistant closure"
(https://brevets-patents.ic.gc.ca/opic-cipo/cpd/eng/patent/1253117/summary.html): spring members
hold the outer cap's drive lugs off the inner cap's; turned the opening way they ride up ramps,
so the outer cap clicks round and the threaded inner cap stays; pushed down, the lugs mesh and
the outer cap turns the inner one. US 4,731,512, "Child resistant closure with easy open
feature for the manually handicapped" (https://patents.justia.com/patent/4731512): the outer
member turns freely on the inner one until axially depressed. US 3,870,182, "Safety cap for
threaded closure" (https://uspto.report/patent/grant/3870182): the outer member fits loosely,
free to turn and to slide a little. The ramps' slipping torque is ASTM D3472's "reverse-ratchet
torque" (the outer cap turned three times counter-clockwise with no vertical force;
https://closuretesting.com/node/128), in general under 10 lbf in = 1.1 N m
(http://beide-productservice.com/prod_view.aspx?FId=t3%3A140%3A3&Id=336&TypeId=140); ASTM D3810
sets the inner cap's removal torque above it, so the ratchet alone never unscrews the cap
(http://www.sis.se/externa-kategorier/astm-standarder/astm-d38101). Here the shell sits on a
preloaded spring (``press_*``, its travel limited to ``press_travel``); the drive lugs mesh past
``press_threshold``; unpushed, ``ratchet_teeth`` ramps per turn each resist up to
``ratchet_torque`` (rising over the ramp, dropping to nothing at the click), below the inner
cap's seat (``lock_torque``). The sources give the mechanism and the torque's ceiling, not a
spring's stiffness or travel: those are this simulation's choices, and the ratchet torque is
scaled to the gripper (its fingers hold about 0.4 N m).

The pinch-twist cap (bottle 3) is one piece: its lugs clear only while both tabs are squeezed
in past ``tab_threshold``. The tabs' outer faces sit at ``cap_radius`` (the cap's wall between
them is ``tab_protrusion`` lower), so a pinch cap and a plain cap of the same ``cap_radius``
have the same diameter where the fingers close.

Lock kinds: "none" (the cap turns with the hand), "push" (the ratchet slips unless the shell is
pressed down past ``press_threshold``), "pinch" (engaged unless both tabs are squeezed in; only
over the first ``pinch_span`` radians of turn, after which the lugs have cleared, as on real
pinch caps).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from howwhy.sims.bottle.names import LOCKS

# Springs are applied as explicit joint forces once per 1/240 s step; a sprung link must be heavy
# enough (m > k dt^2 / 4) for that to stay stable at the stiffnesses below.
SPRING_MASS = 0.1
# pybullet gives a link without a collision shape a near-zero inertia whatever the URDF says;
# the world sets this one (kg m^2) on the cap's inner links, or the solver lets the thread's hold
# swallow a torque on the ratchet joint in series with it.
LINK_INERTIA = 1e-4


@dataclass(frozen=True)
class BottleSpec:
    """Geometry, springs and lock of one bottle (SI units: m, N, N/m, N m, rad)."""

    name: str
    lock: str
    body_radius: float = 0.030
    body_height: float = 0.100
    cap_radius: float = 0.032
    cap_height: float = 0.022
    press_stiffness: float = 3000.0  # spring under a push cap's shell (N/m)
    press_preload: float = 4.0  # spring force at rest (N)
    press_travel: float = 0.008  # how far the shell can be pushed down
    press_threshold: float = 0.005  # push travel at which the drive lugs meet (push lock)
    ratchet_torque: float = 0.25  # peak torque of one ratchet ramp, unpushed shell (N m)
    ratchet_teeth: int = 12  # ramps per turn under a push cap's shell
    lock_torque: float = 6.0  # pinch lugs' hold; a push cap's seated inner cap (N m)
    thread_torque: float = 0.04  # friction of the free thread
    unscrew_angle: float = 1.0  # turn that frees the thread
    off_height: float = 0.025  # lift that counts as "cap off"
    cap_friction: float = 1.0
    tab_angle: float = 0.0  # where the tabs sit around the cap (pinch lock)
    tab_half_width: float = 0.010  # tab half-length along the cap circumference
    tab_protrusion: float = 0.004
    tab_stiffness: float = 10000.0
    tab_threshold: float = 0.0025  # inward travel of each tab that clears the lugs
    pinch_span: float = 0.6  # turn after which pinch lugs no longer engage

    def __post_init__(self):
        """Refuse a lock or spring constants that no bottle could have."""
        if self.lock not in LOCKS:
            raise ValueError(f"bottle {self.name}: lock {self.lock!r} not one of {LOCKS}")
        if not 0 < self.press_threshold <= self.press_travel:
            raise ValueError(f"bottle {self.name}: press_threshold must be in (0, press_travel]")
        if self.lock == "push" and not 0 < self.ratchet_torque < self.lock_torque:
            # ASTM D3810: the seated inner cap outlasts the ratchet, or no push would be needed.
            raise ValueError(f"bottle {self.name}: ratchet_torque must be in (0, lock_torque)")
        if self.lock == "push" and self.ratchet_teeth < 1:
            raise ValueError(f"bottle {self.name}: ratchet_teeth must be at least 1")
        if self.lock == "pinch" and not 0 < self.tab_threshold <= self.tab_protrusion:
            raise ValueError(f"bottle {self.name}: tab_threshold must be in (0, tab_protrusion]")
        if self.lock == "pinch" and not self.tab_protrusion < self.cap_radius:
            raise ValueError(f"bottle {self.name}: tab_protrusion must be below cap_radius")


BOTTLE_1 = BottleSpec("1", "none")
# Bottles 2 and 3 share every parameter, the 32 mm cap (measured over the tabs) included, and
# differ only in the lock kind: the pair on which a probe must find the lock's feel, not its size.
BOTTLE_2 = BottleSpec("2", "push")
BOTTLE_3 = BottleSpec("3", "pinch")
# Generalisation bottles (figure 2.10B): same lock kinds, other size, stiffness and forces.
BOTTLE_4 = BottleSpec(
    "4",
    "none",
    body_radius=0.038,
    body_height=0.080,
    cap_radius=0.041,
    cap_height=0.018,
    thread_torque=0.08,
)
BOTTLE_5 = BottleSpec(
    "5",
    "push",
    body_radius=0.024,
    body_height=0.120,
    cap_radius=0.026,
    cap_height=0.026,
    press_stiffness=6500.0,
    press_preload=9.0,
    press_threshold=0.004,
)
# Modified 3D-printed caps (figure 2.11): lock kinds from the demonstrations, forces far from them.
# Each keeps its lock's haptic signature in the same direction as the demonstration bottle of
# that lock (the grasp's give: a push cap's shell yields under the palm, pinch tabs under the
# fingers, a rigid cap saturates both), only far off in size and in the forces the lock needs.
# Cap 6 (push): wider (36 mm) and grippier; a soft spring with long travel, so the push that
# clears the lugs needs much less force but 9 mm instead of 5 mm of travel.
BOTTLE_6 = replace(
    BOTTLE_2,
    name="6",
    cap_radius=0.036,
    cap_height=0.030,
    press_stiffness=1200.0,
    press_preload=1.5,
    press_travel=0.012,
    press_threshold=0.009,
    cap_friction=1.4,
)
# Cap 7 (pinch): a narrower bottle (30 mm over the tabs, against 32 mm) whose tabs are longer,
# stick out further and are 2.5 times softer: the grasp's squeeze drops further below a rigid
# cap's than on bottle 3 (more give), and the lugs clear only after 5 mm of tab travel.
BOTTLE_7 = replace(
    BOTTLE_3,
    name="7",
    body_radius=0.026,
    cap_radius=0.030,
    tab_protrusion=0.007,
    tab_stiffness=4000.0,
    tab_threshold=0.005,
    tab_half_width=0.012,
)

# One spec per id of names.BOTTLES, in that order.
SPECS: dict[str, BottleSpec] = {
    b.name: b for b in (BOTTLE_1, BOTTLE_2, BOTTLE_3, BOTTLE_4, BOTTLE_5, BOTTLE_6, BOTTLE_7)
}


def get_bottle(name: str | int) -> BottleSpec:
    """Look a bottle up by name.

    Parameters
    ----------
    name : str or int
        The bottle's name, or its number.

    Returns
    -------
    BottleSpec
        The bottle.

    Raises
    ------
    KeyError
        Naming the bottle, when it is unknown.
    """
    key = str(name)
    if key not in SPECS:
        raise KeyError(f"unknown bottle {name!r} (known: {', '.join(SPECS)})")
    return SPECS[key]


def _inertial(mass: float, size: float = 0.01) -> str:
    i = mass * size * size / 6
    return (
        f'<inertial><mass value="{mass}"/>'
        f'<inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _cylinder(radius: float, length: float, z: float, rgba: str) -> str:
    geometry = f'<geometry><cylinder radius="{radius}" length="{length}"/></geometry>'
    origin = f'<origin xyz="0 0 {z}"/>'
    return (
        f'<visual>{origin}{geometry}<material name="m{rgba}"><color rgba="{rgba}"/></material>'
        f"</visual><collision>{origin}{geometry}</collision>"
    )


def _joint(name, kind, parent, child, axis, low, high, xyz="0 0 0"):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>'
        f'<limit lower="{low}" upper="{high}" effort="1000" velocity="10"/></joint>'
    )


def bottle_urdf(spec: BottleSpec) -> str:
    """Write the URDF: body -> twist -> lift -> inner -> press -> ratchet -> cap [-> 2 tabs].

    The body is the fixed base.  ``press`` and ``ratchet`` are fixed joints unless the cap is
    a push cap, so the joint (and link) indices are the same for every bottle.

    Parameters
    ----------
    spec : BottleSpec
        The bottle.

    Returns
    -------
    str
        The URDF text.
    """
    h, ch = spec.body_height, spec.cap_height
    # A pinch cap's wall sits tab_protrusion inside the tabs' outer faces (at cap_radius).
    wall = spec.cap_radius - (spec.tab_protrusion if spec.lock == "pinch" else 0.0)
    cap_shape = _cylinder(wall, ch, ch / 2, "0.9 0.5 0.1 1")
    push = spec.lock == "push"
    links = [
        f'<link name="body">{_inertial(0.0)}{_cylinder(spec.body_radius, h, h / 2, "1 1 1 1")}'
        "</link>",
        # The press spring acts between the inner cap and the shell: both sides are sprung mass.
        f'<link name="twist">{_inertial(0.01)}</link>',
        f'<link name="inner">{_inertial(SPRING_MASS)}</link>',
        f'<link name="press">{_inertial(SPRING_MASS)}</link>',
        f'<link name="cap">{_inertial(0.03)}{cap_shape}</link>',
    ]
    joints = [
        _joint("twist", "revolute", "body", "twist", "0 0 1", -20, 20, f"0 0 {h}"),
        _joint("lift", "prismatic", "twist", "inner", "0 0 1", 0.0, 0.08),
        _joint(
            "press",
            "prismatic" if push else "fixed",
            "inner",
            "press",
            "0 0 1",
            -spec.press_travel,
            0.0,
        ),
        _joint("ratchet", "revolute" if push else "fixed", "press", "cap", "0 0 1", -20, 20),
    ]
    if spec.lock == "pinch":
        r, t, w = wall, spec.tab_protrusion, spec.tab_half_width
        box = f'<geometry><box size="{2 * t} {2 * w} {ch * 0.8}"/></geometry>'
        tab_link = (
            f'{_inertial(SPRING_MASS)}<visual><origin xyz="0 0 0"/>{box}'
            '<material name="tab"><color rgba="0.1 0.4 0.9 1"/></material></visual>'
            f'<collision><origin xyz="0 0 0"/>{box}</collision>'
        )
        for side, sign in (("left", 1.0), ("right", -1.0)):
            # The tab's outer face sits at r + t; pressing moves it inward along -sign * x.
            links.append(f'<link name="tab_{side}">{tab_link}</link>')
            joints.append(
                _joint(
                    f"tab_{side}",
                    "prismatic",
                    "cap",
                    f"tab_{side}",
                    f"{-sign} 0 0",
                    0.0,
                    t,
                    f"{sign * r} 0 {ch / 2}",
                )
            )
    return f'<robot name="bottle_{spec.name}">{"".join(links)}{"".join(joints)}</robot>'
