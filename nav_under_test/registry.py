"""Navigators by name, and the scenario's ``navigator:`` section.

A navigator is a class implementing nav_under_test.interface.Navigator whose constructor takes one
``params`` argument, validated by its ``Params`` pydantic model. Register built-ins in NAVIGATORS as
"module:Class" entry points (nothing is imported until used, so an optional dependency such as
pyorbslam3 never breaks the harness); a scenario may also name any "package.module:Class" directly,
so a user's navigator plugs in without editing this file.
"""

from __future__ import annotations

import importlib
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

#: name -> "module:Class"
NAVIGATORS: dict[str, str] = {
    "reference_vo": "nav_under_test.reference_vo:ReferenceVO",
    "faulty": "nav_under_test.faults:FaultyNavigator",
    "orbslam3": "nav_under_test.orbslam3:OrbSlam3", "external": "nav_under_test.external:ExternalOffline",
}


def navigator_class(kind: str):
    """Resolve a registered name or a "module:Class" entry point to the class. ValueError if unknown."""
    target = NAVIGATORS.get(kind, kind)
    if ":" not in target:
        raise ValueError(f"unknown navigator {kind!r}; expected one of {', '.join(sorted(NAVIGATORS))} "
                         f"or a 'package.module:Class' entry point")
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"navigator {kind!r}: cannot import {module_name}: {exc}") from None
    try:
        return getattr(module, class_name)
    except AttributeError:
        raise ValueError(f"navigator {kind!r}: {module_name} has no {class_name}") from None


class NavigatorSection(BaseModel):
    """``navigator: {kind: reference_vo, params: {...}, isolation: subprocess, timeout_s: 10}``.

    isolation: "in_process" (called directly) or "subprocess" (its own process, so a crash, an
    exit() or a hang becomes a recorded failure), or "network" (a frame client over the frame
    transport, docs/frame_transport.md); None takes the navigator class's ``ISOLATION`` (default
    "in_process"). timeout_s: longest time one frame may take (subprocess and network isolation).
    listen: "HOST:PORT" where a network host waits for an external frame client (a Jetson); None
    starts a local frame client on 127.0.0.1: the built-in Python one, or ``client_command``, a
    shell command that runs the user's own pipeline as the frame client (docs/frame_transport.md),
    ``{connect}`` replaced by the HOST:PORT it must connect to.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str = "reference_vo"
    params: dict[str, Any] = Field(default_factory=dict)
    isolation: Literal["in_process", "subprocess", "network"] | None = None
    timeout_s: float = Field(30.0, gt=0.0)
    listen: str | None = Field(None, pattern=r"^[^:\s]+:\d{1,5}$")
    client_command: str | None = Field(None, min_length=1)

    @property
    def resolved_isolation(self) -> str:
        """The isolation this navigator runs with."""
        return self.isolation or getattr(navigator_class(self.kind), "ISOLATION", "in_process")

    @model_validator(mode="after")
    def _validate_client_command(self) -> "NavigatorSection":
        if self.client_command is not None:
            if self.isolation != "network" or self.listen is not None:
                raise ValueError("client_command needs isolation: network and no listen address (the harness "
                                 "starts the command on this machine)")
            if "{connect}" not in self.client_command:
                raise ValueError("client_command must contain {connect} (the HOST:PORT the client connects to)")
        return self

    @model_validator(mode="after")
    def _validate_params(self) -> "NavigatorSection":
        cls = navigator_class(self.kind)
        params_model = getattr(cls, "Params", None)
        if params_model is not None:
            try:
                params_model(**self.params)
            except ValidationError as exc:  # one line naming navigator.params.<field>
                err = exc.errors(include_url=False)[0]
                where = ".".join(str(p) for p in err["loc"])
                raise ValueError(f"params.{where}: {err['msg']} (navigator {self.kind!r})") from None
        return self

    def build(self):
        """A new navigator instance of this kind with these params."""
        cls = navigator_class(self.kind)
        params_model = getattr(cls, "Params", None)
        return cls(params_model(**self.params) if params_model is not None else dict(self.params))
