"""The ``<robot>`` element of a URDF document, parsed safely: one place for the live learner's
continuous-joint lookup (``live.joint_state_filter``) and the live view's kinematics
(``view.kinematics``)."""

from __future__ import annotations

import xml.etree.ElementTree as ET


def robot_element(text: str, what: str = "URDF") -> ET.Element:
    """The root ``<robot>`` element of the URDF ``text``; a one-line ValueError naming ``what``
    when it declares XML entities (no entity expansion: billion laughs), is not XML, or its root
    is not ``<robot>``."""
    if "<!ENTITY" in text:
        raise ValueError(f"{what} declares XML entities: refused")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"{what} is not XML ({exc})") from None
    if root.tag != "robot":
        raise ValueError(f"{what}'s root is <{root.tag}>, not <robot>")
    return root
