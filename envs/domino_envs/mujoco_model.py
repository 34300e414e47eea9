"""Compiling a MuJoCo model without the ``settotalmass`` deprecation warning, to the same masses.

gymnasium's ``half_cheetah.xml`` sets ``<compiler settotalmass="14"/>``. mujoco 4 deprecates that
attribute and prints ``WARNING: compiler attribute 'settotalmass' is deprecated ...`` to stderr (and
appends it to ``MUJOCO_LOG.TXT``) at every compile, that is at every env creation. :func:`load_model`
reads the XML into an ``MjSpec``, clears the attribute, compiles, and then does what the compiler did
with it, as the warning itself advises: ``mj_setTotalmass`` (which scales every body's mass and inertia
by one factor) and ``mj_setConst``. The compiled model's arrays (``body_mass``, ``body_inertia`` and
every other one) are bit for bit those of ``MjModel.from_xml_path`` (tests/test_hardening.py).
"""

from __future__ import annotations

import mujoco


def load_model(xml_path: str) -> mujoco.MjModel:
    """The compiled model of ``xml_path``, with a ``settotalmass`` applied after compiling."""
    spec = mujoco.MjSpec.from_file(xml_path)
    total_mass = spec.compiler.settotalmass
    if total_mass <= 0:  # MuJoCo's default (-1): the compiler leaves the masses alone
        return spec.compile()
    spec.compiler.settotalmass = -1
    model = spec.compile()
    mujoco.mj_setTotalmass(model, total_mass)
    mujoco.mj_setConst(model, mujoco.MjData(model))  # derived constants follow the scaled masses
    return model
