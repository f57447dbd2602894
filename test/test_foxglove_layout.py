# SPDX-License-Identifier: Apache-2.0
"""docs/foxglove_layout.json: every plotted message path exists in a paper-example recording."""
from __future__ import annotations

import json
from pathlib import Path
import re

import pytest

REPO = Path(__file__).resolve().parent.parent
LAYOUT = REPO / 'docs' / 'foxglove_layout.json'
# The paper example (n = 4, m = 1), recorded by the recorder node (test/data/make_fixtures.py).
RECORDING = REPO / 'test' / 'data' / 'paper_eta0_dt0.01.mcap'
PATH = re.compile(r'(/[\w/]+)\.(\w+)(?:\[(\d+)\])?')
STATUS_COLUMNS = {1: 'gamma_bar', 2: 'V', 4: 'U1'}


@pytest.fixture(scope='module')
def layout() -> dict:
    return json.loads(LAYOUT.read_text())


def leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return leaves(node['first']) + leaves(node['second'])


def plotted(layout: dict) -> dict[str, list[str]]:
    return {panel: [p['value'] for p in config['paths']]
            for panel, config in layout['configById'].items()}


def test_every_panel_is_placed_and_plots_something(layout):
    assert sorted(leaves(layout['layout'])) == sorted(layout['configById'])
    assert all(paths for paths in plotted(layout).values())


def test_message_paths_exist_in_a_recording(layout):
    from ptstab_ros.mcap_reader import read_run
    run = read_run(RECORDING)
    widths = {'/state': ('position', len(run.state.names)),
              '/input': ('effort', len(run.input.names)),
              '/status': ('position', len(run.status.names))}
    scripts = {node['sourceCode'] for node in layout['userNodes'].values()}
    outputs = {re.search(r'export const output = "([^"]+)"', s).group(1): s for s in scripts}
    for path in sum(plotted(layout).values(), []):
        topic, field, index = PATH.fullmatch(path).groups()
        if topic in outputs:
            assert re.search(rf'\b{field}\b', outputs[topic]), path
            continue
        assert topic in run.raw, f'{path}: no topic {topic} in {sorted(run.raw)}'
        assert (field, ) == widths[topic][:1] and int(index) < widths[topic][1], path
        if topic == '/status':
            assert run.status.names[int(index)] == STATUS_COLUMNS[int(index)], path
    for source in scripts:
        inputs = json.loads(re.search(r'export const inputs = (\[[^\]]*\])', source).group(1))
        assert set(inputs) <= set(run.raw), inputs


def test_the_five_quantities_are_plotted(layout):
    paths = set(sum(plotted(layout).values(), []))
    wanted = {'||x||': '/studio_script/x_norm.norm', 'u': '/input.effort[0]',
              'gamma_bar': '/status.position[1]', 'V': '/status.position[2]'}
    wanted.update({f'x{i + 1}': f'/state.position[{i}]' for i in range(4)})
    assert {name for name, path in wanted.items() if path not in paths} == set()
