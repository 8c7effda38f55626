"""The one table of settings: the node's parameters, the pipeline options of fayet_identify
and fayet_fleet, config/fayet_node.yaml and the README's table are all made from it."""

from __future__ import annotations

import importlib.util

import pytest
from support import BAGS, REPO, run_cli

from fayet_ros.cli.fleet import fleet_parser
from fayet_ros.cli.identify import identify_parser
from fayet_ros.cli.options import pipeline_settings
from fayet_ros.pipeline.parameters import PARAMETERS, settings_from
from fayet_ros.pipeline.settings_table import SETTINGS
from fayet_ros.preprocess.preprocessor import PreprocessSettings


def _script():
    spec = importlib.util.spec_from_file_location(
        'settings_table', REPO / 'scripts' / 'settings_table.py'
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_yaml_and_the_readme_are_written_from_the_table() -> None:
    script = _script()
    assert (REPO / 'config' / 'fayet_node.yaml').read_text() == script.node_yaml(), (
        'config/fayet_node.yaml differs from the table: python scripts/settings_table.py'
    )
    readme = (REPO / 'README.md').read_text()
    assert script.readme(readme) == readme, (
        "README.md's table of settings differs from the table: python scripts/settings_table.py"
    )
    table = script.readme_table()
    for s in SETTINGS:
        assert f'`{s.name}`' in table or s.scope == 'offline', s.name


def test_a_drifted_yaml_is_found(tmp_path) -> None:
    script = _script()
    drifted = script.node_yaml().replace('stencil: 3', 'stencil: 4')
    assert drifted != script.node_yaml()
    readme = (REPO / 'README.md').read_text()
    start = readme.index(script.BEGIN)
    drifted_readme = readme[:start] + readme[start:].replace('| 2–5 |', '| 2–6 |', 1)
    assert script.readme(drifted_readme) != drifted_readme


def test_the_node_parameters_are_the_live_settings() -> None:
    live = [s for s in SETTINGS if s.scope != 'offline']
    assert list(PARAMETERS) == [s.name for s in live]
    for s in live:
        default, param = PARAMETERS[s.name]
        assert default == s.default and param == s.param, s.name
    assert 'bounding_ellipsoid' in PARAMETERS


@pytest.mark.parametrize('parser', [identify_parser, fleet_parser])
def test_every_offline_setting_is_an_option_with_the_tables_default(parser) -> None:
    p = parser()
    actions = {a.option_strings[0]: a for a in p._actions if a.option_strings}
    for s in SETTINGS:
        if s.scope == 'live':
            assert s.option is None, s.name
            continue
        action = actions[s.option.flag]
        assert action.default == s.option.default_of(s), s.name


def test_stencil_max_gap_and_spike_gate_reach_the_pipeline() -> None:
    path = str(BAGS / 'payload_noisy')
    args = identify_parser().parse_args([path])
    pre = pipeline_settings(args).preprocess
    core = PreprocessSettings()
    assert (pre.stencil, pre.max_gap, pre.spike_gate) == (
        core.stencil,
        core.max_gap,
        core.spike_gate,
    )
    args = identify_parser().parse_args(
        [path, '--stencil', '2', '--max-gap', '0.1', '--spike-gate', '0']
    )
    pre = pipeline_settings(args).preprocess
    assert (pre.stencil, pre.max_gap, pre.spike_gate) == (2, 0.1, 0.0)


@pytest.mark.parametrize(
    'option', [['--stencil', '9'], ['--stencil', 'x'], ['--max-gap', '0'], ['--spike-gate', '2']]
)
def test_an_option_out_of_its_range_is_a_usage_error(option) -> None:
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), *option)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: '), proc.stderr
    assert option[0] in lines[0] or option[0].lstrip('-').replace('-', '_') in lines[0]


def test_the_node_parameter_bounding_ellipsoid_bounds_the_mass() -> None:
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    pipeline, _ = settings_from(values, output_dir='/tmp')
    assert pipeline.estimator.prior is None
    values['bounding_ellipsoid'] = [0.0, 0.0, 0.05, 0.1, 0.1, 0.2]
    pipeline, _ = settings_from(values, output_dir='/tmp')
    bounds = pipeline.estimator.prior.bounds
    assert bounds is not None and 'ellipsoid' in bounds.source
    values['bounding_ellipsoid'] = [0.0, 0.0, 0.05, 0.1, -0.1, 0.2]
    with pytest.raises(ValueError, match='semi-axes'):
        settings_from(values, output_dir='/tmp')


def test_the_defaults_written_in_the_table_are_the_settings_classes() -> None:
    # the table imports no numpy (fayet_identify --help); its defaults are copies
    from fayet_ros.core.estimator import EstimatorSettings
    from fayet_ros.pipeline.config import BIAS_MODES, PipelineSettings
    from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO, SPAN_PER_HZ

    core, pipeline = PreprocessSettings(), PipelineSettings()
    owners = {
        **{n: core for n in ('wrench_frame', 'cutoff', 'latency', 'jump', 'spike_gate')},
        **{n: core for n in ('stencil', 'max_gap')},
        **{n: pipeline for n in ('window', 'min_duration', 'state_file', 'state_period')},
        'half_life': EstimatorSettings(),
    }
    by_name = {s.name: s for s in SETTINGS}
    for name, owner in owners.items():
        default = by_name[name].default
        assert default == getattr(owner, name) and type(default) is type(getattr(owner, name))
    assert tuple(by_name['gravity'].default) == core.gravity
    bias, cutoff = by_name['bias'].option, by_name['cutoff'].option
    assert bias is not None and bias.choices == BIAS_MODES
    assert cutoff is not None
    assert f'(default {core.cutoff:g};' in cutoff.help
    assert f'at most {MAX_CUTOFF_RATIO:g} x the pose rate' in cutoff.help
    assert f'({MAX_CUTOFF_RATIO * 200:g} Hz for 200 Hz poses)' in cutoff.help
    assert f'spans about {SPAN_PER_HZ:.1f} / HZ s' in cutoff.help
