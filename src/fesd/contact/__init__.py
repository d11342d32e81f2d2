"""Rigid bodies with contacts: impacts and friction by the time-freezing reformulation."""

from fesd.contact.model import ContactModel
from fesd.contact.ocp import ContactOcp, ContactOcpResult
from fesd.contact.simulate import (
    ContactPhase,
    ContactSimResult,
    ContactTrajectory,
    Impact,
    phases_of,
    physical_result,
    simulate_contact,
)
from fesd.contact.time_freezing import TimeFreezing, TimeFreezingOptions, elastic_constants

__all__ = [
    "ContactModel",
    "ContactOcp",
    "ContactOcpResult",
    "ContactPhase",
    "ContactSimResult",
    "ContactTrajectory",
    "Impact",
    "TimeFreezing",
    "TimeFreezingOptions",
    "elastic_constants",
    "phases_of",
    "physical_result",
    "simulate_contact",
]
