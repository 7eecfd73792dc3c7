"""What the analyses take as the controller under study: a registered name (built with its
default gains for the robot, optionally overridden) or any controller object (docs/extending.md)."""

from __future__ import annotations

from ..controllers import GainError, check_controller, get, spec_of
from ..controllers.base import describe_controller
from ..controllers.registry import ControllerSpec
from ..model.params import AcrobotParams


def controller_label(controller) -> str:
    """The name a controller object is reported under: its ``name`` attribute, else what
    :func:`~atlas_balance.controllers.base.describe_controller` records."""
    name = getattr(controller, "name", None)
    return str(name) if name else str(describe_controller(controller)["controller"])


def resolve_controller(params: AcrobotParams, controller, gains: dict | None = None, limits=None
                       ) -> tuple[str, object, ControllerSpec | None]:
    """(label, controller object, its registered spec or None) of a registered name, built for
    ``params`` (and the run's waist ``limits``, for a controller that plans with them) with
    ``gains`` overriding its defaults, or of a controller object as it is."""
    if isinstance(controller, str):
        spec = get(controller)
        return controller, spec.make(params, limits=limits, **(gains or {})), spec
    if gains:
        raise GainError(f"gains ({', '.join(gains)}) apply to a controller given by its registered name; "
                        f"build the object {controller!r} with its gains instead")
    check_controller(controller)
    return controller_label(controller), controller, spec_of(controller)
