"""Writes foxglove/esail.json, the Foxglove layout of the service (docs/foxglove.md).

Built with the layout classes of the foxglove-sdk package (``foxglove.layouts``) so
that the file has the app's layout format; run it again after changing the panels:

    python foxglove/make_layout.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

TETHERS = 4
HERE = Path(__file__).resolve().parent


def _plot(title: str, topic: str, field: str, stride: int, label: str, unit: str):
    """A plot of ``topic.field[stride*j]`` for every tether j against the header stamp."""
    series = [fl.PlotSeries(value=f"{topic}.{field}[{stride * j}]", label=f"{label} {j + 1}",
                            timestamp_method="headerStamp") for j in range(TETHERS)]
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=series, show_legend=True, legend_display="top", x_axis_val="timestamp",
        y_axis_label=unit))


def layout() -> fl.Layout:
    """The layout: 3-D scene | three plots; /diagnostics and the controls below."""
    scene = fl.ThreeDeePanel(title="tethers in esail_body (colour: tension, N)",
                             config=fl.ThreeDeeConfig(
        follow_tf="esail_body", follow_mode="follow-pose",
        topics={
            "/esail/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True),
            "/esail/tethers/points": fl.BaseRendererPointCloudTopicSettings(
                visible=True, point_size=6, color_mode="colormap", color_field="tension",
                color_map="turbo"),
        }))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=_plot(
            "in-plane libration (rad, < 0 lagging)", "/esail/tethers/libration", "position",
            2, "tether", "rad")),
        fl.SplitItem(proportion=1, content=_plot(
            "remote-unit spin rate about Z_b (rad/s)", "/esail/remote_units", "velocity",
            1, "remote unit", "rad/s")),
        fl.SplitItem(proportion=1, content=_plot(
            "tension at the hub (N)", "/esail/tethers/reels", "effort", 1, "tether", "N")),
    ])
    controls = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=fl.ServiceCallPanel(
            title="pause", config=fl.ServiceCallConfig(
                service_name="/esail/esail_simulator/pause", request_payload='{"data": true}',
                button_text="pause"))),
        fl.SplitItem(proportion=1, content=fl.ServiceCallPanel(
            title="resume", config=fl.ServiceCallConfig(
                service_name="/esail/esail_simulator/pause", request_payload='{"data": false}',
                button_text="resume"))),
        fl.SplitItem(proportion=1, content=fl.ServiceCallPanel(
            title="step one control period", config=fl.ServiceCallConfig(
                service_name="/esail/esail_simulator/step", request_payload="{}",
                button_text="step"))),
        fl.SplitItem(proportion=1, content=fl.ServiceCallPanel(
            title="reset", config=fl.ServiceCallConfig(
                service_name="/esail/esail_simulator/reset", request_payload="{}",
                button_text="reset"))),
        fl.SplitItem(proportion=1, content=fl.PublishPanel(
            title="jam tether J", config=fl.PublishConfig(
                topic_name="/esail/fault/jam", datatype="std_msgs/msg/UInt8",
                button_text="jam", value='{"data": 1}'))),
    ])
    bottom = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.RawMessagesPanel(
            title="/diagnostics", config=fl.RawMessagesConfig(topic_path="/diagnostics"))),
        fl.SplitItem(proportion=1, content=controls),
    ])
    top = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=plots)])
    return fl.Layout(content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=top), fl.SplitItem(proportion=2, content=bottom)]))


def main() -> int:
    out = HERE / "esail.json"
    out.write_text(json.dumps(json.loads(layout().to_json()), indent=2) + "\n")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
