# Copyright 2026 damper_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""The parameter registry, the validation rules and the ROS 2 parameter file loader."""

import math
import os
import re

from damper_ros.core.paramfile import load_parameter_file, ParameterFileError
from damper_ros.core.params import (
    markdown_table,
    MODEL_SPECS,
    ModelParams,
    NODE_NAME,
    NodeSettings,
    SPECS,
    validate_settings,
    yaml_text,
)
import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'damper.yaml')


def test_config_file_holds_every_parameter_at_its_default():
    with open(CONFIG, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    values = doc[NODE_NAME]['ros__parameters']
    assert set(values) == set(SPECS)
    for name, spec in SPECS.items():
        value = tuple(values[name]) if spec.kind is tuple else values[name]  # YAML: a list
        assert value == spec.default and type(value) is spec.kind, name
    # the loader reads it and the model accepts it
    values, warnings = load_parameter_file(CONFIG)
    assert ModelParams.from_mapping(values) == ModelParams() and warnings == []


def test_config_file_and_docs_are_generated_from_the_registry():
    with open(CONFIG, encoding='utf-8') as fh:
        text = fh.read()
    assert text.endswith(yaml_text()), 'regenerate: python -m damper_ros.core.params --yaml'
    with open(os.path.join(ROOT, 'docs', 'PARAMETERS.md'), encoding='utf-8') as fh:
        assert markdown_table() in fh.read(), 'regenerate: python -m damper_ros.core.params'


def test_table1_values():
    p = ModelParams()
    assert p.A_m == pytest.approx(0.0465**2 * math.pi / 4, rel=1e-15)
    assert (p.R_u0, p.R_u1, p.R_l0, p.R_l1) == (0.0031 / 2, 0.0046 / 2, 0.0055 / 2, 0.004 / 2)
    assert (p.n_u, p.n_l, p.n_s_u, p.n_s_l) == (2, 2, 16, 16)
    assert p.rho == 0.835 and p.dt == 1e-4 and p.dt_ns == 100_000


def _msg_names(exc, name, value):
    text = str(exc)
    assert (
        f"'{name}'" in text and repr(value) in text and ('range' in text or 'allowed' in text)
    ), text


BAD_VALUES = [
    ('M_u', -1.0),
    ('M_l', 0.0),
    ('K_u', 0.0),
    ('K_l', -5.0),
    ('mu', 0.0),
    ('rho', -0.1),
    ('C_d', 0.0),
    ('C_d', 1.2),
    ('L_m', 0.0),
    ('A_m', -1.0),
    ('r_u', 0.0),
    ('L_l', -1e-3),
    ('R_u0', 0.0),
    ('t_u0', -1e-5),
    ('n_u', 0),
    ('n_s_l', -3),
    ('dt', 0.0),
    ('dt', 1.0),
    ('mu', math.nan),
    ('K_u', math.inf),
    ('M_u', -math.inf),
    ('C_m_max', 0.0),
]


@pytest.mark.parametrize('name,value', BAD_VALUES)
def test_each_range_rule_refuses_with_a_named_message(name, value):
    with pytest.raises(ValueError) as exc:
        ModelParams().replace(**{name: value})
    _msg_names(exc.value, name, value)


@pytest.mark.parametrize(
    'name,value,rule',
    [
        ('R_u1', 0.0015, 'R_u1 > R_u0'),
        ('R_l1', 0.003, 'R_l1 < R_l0'),
        ('t_u0', 0.0016, 'min(R_u0, R_u1)'),
        ('t_l0', 0.0021, 'min(R_l0, R_l1)'),
        ('u_u0', -0.01, 'initial gap'),
        ('u_l0', 0.01, 'initial gap'),
    ],
)
def test_geometry_rules_refuse_with_the_rule(name, value, rule):
    with pytest.raises(ValueError) as exc:
        ModelParams().replace(**{name: value})
    _msg_names(exc.value, name, value)
    assert rule in str(exc.value)


def test_types_are_refused_like_ros_does():
    with pytest.raises(
        ValueError, match=r"'K_u' = 25240 has type integer; expected a double \(write 25240.0\)"
    ):
        ModelParams().replace(K_u=25240)
    with pytest.raises(ValueError, match="'n_u' = 2.0 has type double; expected an integer"):
        ModelParams().replace(n_u=2.0)
    with pytest.raises(ValueError, match="'mu' = 'thick' has type string"):
        ModelParams().replace(mu='thick')
    with pytest.raises(ValueError, match="'M_u' = True has type bool"):
        ModelParams().replace(M_u=True)


def test_node_settings_rules():
    with pytest.raises(
        ValueError, match="'input_qos' = 'fast' is not allowed; allowed: one of reliable"
    ):
        NodeSettings(input_qos='fast')
    with pytest.raises(ValueError) as exc:
        validate_settings(ModelParams(), NodeSettings(max_substeps=5))
    _msg_names(exc.value, 'max_substeps', 5)
    validate_settings(ModelParams(), NodeSettings(max_substeps=10))  # 1 kHz, dt 1e-4: exactly 10


def _write(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_loader_accepts_wildcard_and_node_key_with_node_key_winning(tmp_path):
    path = _write(
        tmp_path,
        '/**:\n  ros__parameters:\n    rho: 835.0\n    mu: 0.03\n'
        'damper_node:\n  ros__parameters:\n    mu: 0.04\n    dt: 1e-4\n    use_sim_time: true\n',
    )
    values, warnings = load_parameter_file(path)
    assert values == {'rho': 835.0, 'mu': 0.04, 'dt': 1e-4} and warnings == []


@pytest.mark.parametrize(
    'text,pattern',
    [
        (
            'damper_node:\n  ros__parameters:\n    K_u: 25240\n',
            r"'K_u' = 25240 has type integer.*write 25240.0",
        ),
        (
            'damper_node:\n  ros__parameters:\n    M_u: -0.04\n',
            r"'M_u' = -0.04 is out of range; allowed range \(0, inf\) kg",
        ),
        ('damper_node:\n  ros__parameters:\n    rhoo: 1.0\n    strict_parameters: true\n',
         r"unknown parameter 'rhoo'.*did you mean 'rho'\? \(strict_parameters is true\)"),
        ('damper_node:\n  rho: 1.0\n', r"'damper_node/rho' is a number; expected a node section"),
        ('damper_node:\n  ros__parameters:\n    rho: [1.0\n', r'not valid YAML at line'),
        ('- 1\n- 2\n', r'expected a mapping'),
        ('damper_node:\n  ros__parameters:\n    R_u1: 0.001\n', r"'R_u1' = 0.001 .*R_u1 > R_u0"),
    ],
)
def test_loader_refuses_bad_files_naming_file_and_parameter(tmp_path, text, pattern):
    path = _write(tmp_path, text)
    with pytest.raises(ParameterFileError) as exc:
        load_parameter_file(path)
    assert str(exc.value).startswith(f'parameter file {path}') and '\n' not in str(exc.value)
    assert re.search(pattern, str(exc.value)), str(exc.value)


def test_loader_missing_file(tmp_path):
    with pytest.raises(ParameterFileError, match='nope.yaml: not found'):
        load_parameter_file(str(tmp_path / 'nope.yaml'))


#: An SI unit as the specs write them: products (a space) and quotients of base symbols with
#: powers (``kg/m^3``, ``N s/m``, ``Pa s``), or 1 for a pure number.
SI_UNIT = re.compile(r'1|(?:kg|m|s|N|Pa|Hz)(?:\^-?\d)?(?:[ /](?:kg|m|s|N|Pa|Hz)(?:\^-?\d)?)*')


def test_every_spec_has_unit_description_and_a_default_inside_its_range():
    for spec in SPECS.values():
        assert spec.description, spec.name
        if spec.kind in (str, bool, tuple):
            assert spec.unit == '', spec.name
        else:
            assert SI_UNIT.fullmatch(spec.unit), (spec.name, spec.unit)
        spec.check(spec.default)
    # the pure numbers are the counts and the discharge coefficient C_d, no other
    pure = {s.name for s in SPECS.values() if s.unit == '1' and s.kind is float}
    assert pure == {'C_d'}, pure
    assert [s.name for s in MODEL_SPECS][:3] == ['rho', 'mu', 'C_d']


def test_input_stamp_and_input_type_must_agree():
    """Header needs a stamped message; clock and source are for a Float64's DDS stamps."""
    p = ModelParams()
    validate_settings(p, NodeSettings(input_type='joint_state'))  # auto: header
    validate_settings(p, NodeSettings(input_type='joint_state', input_stamp='receipt'))
    with pytest.raises(ValueError, match="'input_stamp' = 'header' is not allowed"):
        validate_settings(p, NodeSettings(input_stamp='header'))
    with pytest.raises(ValueError, match="'input_stamp' = 'clock' is not allowed"):
        validate_settings(p, NodeSettings(input_type='joint_state', input_stamp='clock'))
    assert NodeSettings().stamp_mode == 'clock'
    assert NodeSettings(input_type='joint_state').stamp_mode == 'header'
    with pytest.raises(ValueError, match="'wrench_topic' = 'a b' is not allowed"):
        NodeSettings(wrench_topic='a b')
