"""Interface types by name, and messages to and from YAML, for the `ros2` verbs.

ros2cli does this with rosidl_runtime_py (get_message, message_to_yaml, message_to_csv,
set_message_fields); the PyPI wheels of this venv do not ship it, so small equivalents with
the same output stand in for it and are used only when it cannot be imported.
"""
from __future__ import annotations

import array
import importlib
import sys

import numpy
import yaml

KINDS = ('msg', 'srv', 'action')


def interface(identifier: str, kind: str = 'msg'):
    """The Python class of a message, service or action type ('pkg/msg/Name', or 'pkg/Name'
    for ``kind``'s default), by importlib as rosidl_runtime_py's get_interface does;
    ValueError naming it when there is none."""
    if kind not in KINDS:
        raise ValueError(f'kind must be one of {KINDS}')
    parts = identifier.split('/')
    if len(parts) == 2:
        parts.insert(1, kind)
    if len(parts) != 3 or not all(parts) or parts[1] != kind:
        raise ValueError(f"'{identifier}' is not the full name of a {kind} type "
                         f"(e.g. 'std_msgs/{kind}/Name')")
    try:
        cls = getattr(importlib.import_module(f'{parts[0]}.{kind}'), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"no {kind} type '{identifier}' (is its package built and sourced?)") \
            from None
    wanted = {'msg': ('SLOT_TYPES',), 'srv': ('Request', 'Response'),
              'action': ('Goal', 'Result', 'Feedback')}[kind]
    if not all(hasattr(cls, a) for a in wanted):
        raise ValueError(f"'{identifier}' is not a {kind} type")
    return cls


def _element_class(value_type):
    """The message class of a rosidl NamespacedType (the element of a message sequence)."""
    return getattr(importlib.import_module('.'.join(value_type.namespaces)), value_type.name)


def _type_name(value_type) -> str:
    from rosidl_parser import definition as d
    if isinstance(value_type, d.BasicType):
        return value_type.typename
    if isinstance(value_type, d.AbstractWString):
        return 'wstring'
    if isinstance(value_type, d.AbstractString):
        return 'string'
    if isinstance(value_type, d.NamespacedType):
        return '/'.join(value_type.namespaced_name())
    return 'unknown'


def _array_info(value, slot_type) -> str:
    """What --no-arr prints instead of an array's values (rosidl_runtime_py's wording)."""
    from rosidl_parser import definition as d
    name = _type_name(slot_type.value_type)
    if isinstance(slot_type, d.Array):
        return f'<array type: {name}[{slot_type.size}]>'
    if isinstance(slot_type, d.BoundedSequence):
        return f'<sequence type: {name}[{slot_type.maximum_size}], length: {len(value)}>'
    return f'<sequence type: {name}, length: {len(value)}>'


def _fields(msg):
    """(name, rosidl slot type) of each field, in the order of the .msg file."""
    return zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES)


def _plain(value, slot_type=None, truncate_length=None, no_arr=False, no_str=False):
    """A field's value as plain Python data (dicts in field order), truncated like ros2cli."""
    if isinstance(value, bytes):
        text = ''.join(chr(c) for c in value[:truncate_length])
        return text + '...' if truncate_length is not None and len(value) > truncate_length \
            else text
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        if no_arr and slot_type is not None:
            return _array_info(value, slot_type)
        items = [_plain(v, None, truncate_length, no_arr, no_str)
                 for v in value[:truncate_length]]
        if truncate_length is not None and len(value) > truncate_length:
            items.append('...')
        return tuple(items) if isinstance(value, tuple) else items
    if isinstance(value, numpy.number):
        return value.item()
    if isinstance(value, (bool, int, float)):
        return value
    return _message_to_dict(value, truncate_length, no_arr, no_str)


def _message_to_dict(msg, truncate_length=None, no_arr=False, no_str=False) -> dict:
    return {name: _plain(getattr(msg, name), slot, truncate_length, no_arr, no_str)
            for name, slot in _fields(msg)}


class _Dumper(yaml.SafeDumper):
    """Keeps the fields in message order."""


_Dumper.add_representer(tuple, lambda dumper, data: dumper.represent_list(data))


def _message_to_yaml(msg, *, truncate_length=None, no_arr=False, no_str=False,
                     flow_style=False) -> str:
    return yaml.dump(_message_to_dict(msg, truncate_length, no_arr, no_str), Dumper=_Dumper,
                     sort_keys=False, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style)


def _message_to_csv(msg, *, truncate_length=None, no_arr=False, no_str=False) -> str:
    def text(value, slot_type=None):
        if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
            if no_arr and slot_type is not None:
                return _array_info(value, slot_type)
            out = [text(v) for v in value[:truncate_length]]
            if truncate_length is not None and len(value) > truncate_length:
                out.append('...')
            return ','.join(out)
        if isinstance(value, (bool, bytes, float, int, str, numpy.number)):
            if no_str and isinstance(value, str):
                return f'<string length: <{len(value)}>>'
            if isinstance(value, (bytes, str)) and truncate_length is not None \
                    and len(value) > truncate_length:
                value = value[:truncate_length] + (b'...' if isinstance(value, bytes)
                                                   else '...')
            return str(value)
        return _message_to_csv(value, truncate_length=truncate_length, no_arr=no_arr,
                               no_str=no_str)
    return ','.join(text(getattr(msg, name), slot) for name, slot in _fields(msg))


def _set_message_fields(msg, values) -> None:
    """Fill ``msg`` from a dict of field values (nested dicts for nested messages); raises
    AttributeError for a field the message does not have, TypeError or ValueError for a value
    of the wrong kind."""
    from rosidl_parser.definition import AbstractNestedType, NamespacedType
    if not isinstance(values, dict):
        raise TypeError(f"Value '{values}' is expected to be a dictionary but is a "
                        f'{type(values).__name__}')
    slots = dict(_fields(msg))
    for name, value in values.items():
        if name not in slots:
            raise AttributeError(f"'{type(msg).__name__}' has no field '{name}'")
        field = getattr(msg, name)
        if isinstance(field, array.array):
            value = array.array(field.typecode, value)
        elif isinstance(field, numpy.ndarray):
            value = numpy.array(value, dtype=field.dtype)
        elif hasattr(field, 'get_fields_and_field_types'):
            sub = type(field)()
            _set_message_fields(sub, value)
            value = sub
        elif type(value) is not type(field):
            value = type(field)(value)
        slot = slots[name]
        if isinstance(slot, AbstractNestedType) and isinstance(slot.value_type, NamespacedType):
            element = _element_class(slot.value_type)
            items = []
            for item in value:
                sub = element()
                _set_message_fields(sub, item)
                items.append(sub)
            value = items
        setattr(msg, name, value)


try:       # ros2cli's own conversions, where the venv has them
    from rosidl_runtime_py import message_to_csv, message_to_yaml, set_message_fields
except ImportError:
    message_to_yaml, message_to_csv, set_message_fields = (
        _message_to_yaml, _message_to_csv, _set_message_fields)


def fill(msg, text: str | None):
    """``msg`` filled from YAML ``text`` (e.g. "{path_name: line}"; empty: the defaults);
    ValueError with the reason when it does not fit the type."""
    try:
        values = yaml.safe_load(text) if text else None
    except yaml.YAMLError as error:
        raise ValueError(f'not YAML: {error}') from None
    if values is None:
        return msg
    try:
        set_message_fields(msg, values)
    except (AttributeError, TypeError, ValueError, AssertionError) as error:
        raise ValueError(str(error) or repr(error)) from None
    return msg


def typed_message(identifier: str, kind: str, part: str, text: str, invalid: str,
                  unfilled: str):
    """(the interface class of ``identifier``, its ``part`` ('Goal', 'Request') filled from
    YAML ``text``); ValueError '<invalid>: why' for a type that is not there, '<unfilled>:
    why' for values that do not fit it (ros2cli's wordings differ by verb)."""
    try:
        cls = interface(identifier, kind)
    except ValueError as error:
        raise ValueError(f'{invalid}: {error}') from None
    try:
        return cls, fill(getattr(cls, part)(), text)
    except ValueError as error:
        raise ValueError(f'{unfilled}: {error}') from None
