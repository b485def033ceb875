"""The registry of team policies the blue side can fly, by name.

It holds only the mapping, so the config can check `SwarmConfig.enemy` against it without
importing the policies (which import the config); `pipeline.env.policies` fills it when the
package loads.
"""

from __future__ import annotations

from typing import Any, Callable

ENEMY_POLICIES: dict[str, Callable[..., Any]] = {}
