"""A dust storm as a world process of your own (examples/world_process/README.md).

Storms arrive at random (exponential gaps, mean ``every_hours``) and last
``lasts_hours``. While one blows, nobody goes out on EVA (anyone outside comes in
at once) and the dust degrades the link to Earth: asking a ground controller costs
``ground_extra_cost`` more, or, with ``ground_link_down: true``, they cannot be
asked at all.

Run it with ``mission-sim --import examples/world_process/dust_storm.py SCENARIO``.
"""

from __future__ import annotations

from mission.processes import world_process


@world_process("dust_storm")
def dust_storm(
    world,
    rng,
    *,
    every_hours: float = 48.0,
    lasts_hours: float = 10.0,
    ground_extra_cost: float = 50.0,
    ground_link_down: bool = False,
):
    if not (every_hours > 0 and lasts_hours > 0 and ground_extra_cost >= 0):
        raise ValueError(
            "dust_storm: every_hours and lasts_hours must be > 0 and ground_extra_cost >= 0 "
            f"(got {every_hours!r}, {lasts_hours!r}, {ground_extra_cost!r})"
        )
    while True:
        yield world.after_hours(rng.exponential(every_hours))
        for crew in world.crew:
            crew.bar("eva")
            if crew.location == crew.location_code("eva"):
                crew.move_to("habitat")
        for controller in world.ground:
            if ground_link_down:
                controller.set_condition(available=False)
            else:
                controller.set_condition(extra_cost=ground_extra_cost)
        yield world.after_hours(lasts_hours)
        for crew in world.crew:
            crew.allow("eva")
        for controller in world.ground:
            controller.set_condition(available=True, extra_cost=0.0)
