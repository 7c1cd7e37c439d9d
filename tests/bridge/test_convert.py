"""Message conversion both ways (docs/rosbridge-protocol.md "Message conversion") on real genpy classes: the
installed ROS packages plus types generated at run time by genpy for the field kinds they lack."""
import base64
import json
import math

import genpy
import genpy.dynamic
import pytest
import roslib.message
from geometry_msgs.msg import PoseStamped, PoseWithCovariance
from std_msgs.msg import Float64MultiArray, Header, String, UInt8MultiArray
from visualization_msgs.msg import Marker

from unity_bridge.protocol import frames
from unity_bridge.protocol.convert import ConversionError, Converters

ALL_KINDS = """
Header header
time t
duration d
time[] ts
uint8[] blob
uint8[4] quad
char[] chars
int8 i8
uint16 u16
int64 i64
uint64 u64
float32 f32
float64[3] f3
float64[] fs
bool flag
bool[] flags
string s
string[] ss
geometry_msgs/Point p
geometry_msgs/Point[2] pts
int32 LIMIT=7
string NAME=bob
"""
SEP = "\n" + "=" * 80 + "\n"
KINDS = genpy.dynamic.generate_dynamic(
    "bridgetest/AllKinds", ALL_KINDS + SEP + "MSG: std_msgs/Header\n" + Header._full_text + SEP +
    "MSG: geometry_msgs/Point\n" + roslib.message.get_message_class("geometry_msgs/Point")._full_text
)["bridgetest/AllKinds"]


def resolve(name):
    cls = KINDS if name == "bridgetest/AllKinds" else roslib.message.get_message_class(name)
    if cls is None:
        raise LookupError(name)
    return cls


@pytest.fixture
def conv():
    nonfinite = []
    c = Converters(resolve, now=lambda: genpy.Time(123, 456), on_nonfinite=lambda t, p: nonfinite.append((t, p)))
    c.nonfinite = nonfinite
    return c


def test_every_field_kind_round_trips(conv):
    d = {"header": {"seq": 3, "stamp": {"secs": 5, "nsecs": 6}, "frame_id": "w"},
         "t": {"secs": 1700000000, "nsecs": 999999999}, "d": {"secs": -2, "nsecs": 500},
         "ts": [{"secs": 1, "nsecs": 2}], "blob": base64.b64encode(b"\x00\xffab").decode(),
         "quad": [1, 2, 3, 255], "chars": base64.b64encode(b"hi").decode(), "i8": -128, "u16": 65535,
         "i64": -2 ** 63, "u64": 2 ** 64 - 1, "f32": 1, "f3": [0.5, 1, -2.25], "fs": [1.5], "flag": True,
         "flags": [True, False], "s": "héllo ✓", "ss": ["a", ""], "p": {"x": 1.0, "y": 2, "z": 3.5},
         "pts": [{"x": 1}, {"y": 2}]}
    m = conv.from_json(KINDS, d)
    assert m.t == genpy.Time(1700000000, 999999999) and m.d == genpy.Duration(-2, 500)
    assert m.blob == b"\x00\xffab" and m.quad == bytes([1, 2, 3, 255]) and m.chars == b"hi"
    assert isinstance(m.f32, float) and m.pts[1].y == 2.0
    # Serialize with genpy and read it back: the message is a valid ROS message, not only a Python object.
    import io
    buf = io.BytesIO()
    m.serialize(buf)
    back = KINDS()
    back.deserialize(buf.getvalue())
    out = conv.to_json(back)
    expect = dict(d, f32=1.0, p={"x": 1.0, "y": 2.0, "z": 3.5}, quad=base64.b64encode(bytes([1, 2, 3, 255])).decode(),
                  f3=[0.5, 1.0, -2.25], pts=[{"x": 1.0, "y": 0.0, "z": 0.0}, {"x": 0.0, "y": 2.0, "z": 0.0}])
    assert out == expect
    json.loads(frames.encode(out))  # encodable, ASCII
    assert frames.encode(out).isascii()


def test_uint8_list_in_base64_out(conv):
    m = conv.from_json(UInt8MultiArray, {"data": [0, 1, 254, 255]})
    assert m.data == bytes([0, 1, 254, 255])
    assert conv.to_json(m)["data"] == base64.b64encode(bytes([0, 1, 254, 255])).decode()


def test_fixed_arrays_checked(conv):
    with pytest.raises(ConversionError, match=r"^covariance: expected exactly 36 elements"):
        conv.from_json(PoseWithCovariance, {"covariance": [0.0] * 35})
    with pytest.raises(ConversionError, match="quad: expected exactly 4 bytes"):
        conv.from_json(KINDS, {"quad": [1, 2]})
    assert len(conv.from_json(PoseWithCovariance, {"covariance": [1] * 36}).covariance) == 36


def test_nan_and_inf_become_null_and_are_reported(conv):
    m = Float64MultiArray(data=[1.0, math.nan, math.inf])
    assert conv.to_json(m)["data"] == [1.0, None, None]
    p = PoseStamped()
    p.pose.position.x = -math.inf
    out = conv.to_json(p)
    assert out["pose"]["position"]["x"] is None
    assert ("std_msgs/Float64MultiArray", "data[1]") in conv.nonfinite
    assert ("geometry_msgs/Point", "x") in conv.nonfinite
    frames.encode(out)  # no NaN reaches the JSON text (allow_nan=False would raise)
    # null back in is NaN (the inverse), not an error
    assert math.isnan(conv.from_json(KINDS, {"f32": None}).f32)


def test_header_stamp_now_when_omitted(conv):
    m = conv.from_json(PoseStamped, {"header": {"frame_id": "Unity"}})
    assert m.header.stamp == genpy.Time(123, 456) and m.header.frame_id == "Unity"
    assert conv.from_json(PoseStamped, {}).header.stamp == genpy.Time(123, 456)
    m = conv.from_json(PoseStamped, {"header": {"stamp": {"secs": 1, "nsecs": 2}}})
    assert m.header.stamp == genpy.Time(1, 2)
    assert conv.from_json(Header, {"stamp": "now"}).stamp == genpy.Time(123, 456)


def test_missing_fields_keep_defaults_and_constants_exist(conv):
    m = conv.from_json(Marker, {"ns": "x"})
    assert m.ns == "x" and m.lifetime == genpy.Duration(0) and m.scale.x == 0.0
    assert KINDS.LIMIT == 7 and "LIMIT" not in conv.to_json(KINDS())


@pytest.mark.parametrize("cls,obj,match", [
    (String, {"data": 5}, r"data: expected a string, got an integer"),
    (String, {"dat": "x"}, r"dat: unknown field of std_msgs/String \(fields: data\)"),
    (String, ["x"], r"expected an object for std_msgs/String, got an array"),
    (PoseStamped, {"pose": {"position": {"x": "1"}}}, r"pose\.position\.x: expected a number \(float64\), got a string"),
    (PoseStamped, {"header": {"seq": 1.5}}, r"header\.seq: expected an integer \(uint32\), got a number"),
    (PoseStamped, {"header": {"seq": -1}}, r"header\.seq: -1 is out of range for uint32"),
    (PoseStamped, {"header": {"stamp": {"secs": 1.5}}}, r"header\.stamp\.secs: expected an integer"),
    (PoseStamped, {"header": {"stamp": 12}}, r"header\.stamp: expected an object"),
    (KINDS, {"flag": "yes"}, r"flag: expected a boolean, got a string"),
    (KINDS, {"blob": "not base64!"}, r"blob: expected base64 text or an array of 0\.\.255"),
    (KINDS, {"blob": [1, 256]}, r"blob\[1\]: expected an integer 0\.\.255"),
    (KINDS, {"fs": 1.0}, r"fs: expected an array of float64, got a number"),
    (KINDS, {"f32": True}, r"f32: expected a number \(float32\), got a boolean"),
    (KINDS, {"pts": [{"x": 1}, {"w": 2}]}, r"pts\[1\]\.w: unknown field of geometry_msgs/Point"),
    (KINDS, {"i8": 128}, r"i8: 128 is out of range for int8"),
])
def test_bad_values_name_the_field(conv, cls, obj, match):
    with pytest.raises(ConversionError, match=match):
        conv.from_json(cls, obj)


def test_ints_accepted_for_floats_not_the_reverse(conv):
    assert conv.from_json(PoseStamped, {"pose": {"position": {"x": 2}}}).pose.position.x == 2.0
    with pytest.raises(ConversionError):
        conv.from_json(PoseStamped, {"header": {"seq": 2.0}})


def test_ros2_time_field_names_accepted(conv):
    m = conv.from_json(Header, {"stamp": {"sec": 7, "nanosec": 8}})
    assert m.stamp == genpy.Time(7, 8)


def test_converters_are_cached_per_type(conv):
    conv.to_json(PoseStamped())
    f = conv._to_json[PoseStamped]
    conv.to_json(PoseStamped())
    assert conv._to_json[PoseStamped] is f


def test_nonfinite_choices_finite_and_literal(conv):
    m = KINDS(f32=math.inf, f3=[math.nan, -math.inf, 1.5], fs=[math.inf], p=genpy.message.Message.__new__(
        roslib.message.get_message_class("geometry_msgs/Point")))
    m.p.x, m.p.y, m.p.z = math.nan, 2.0, -math.inf
    fin = conv.to_json(m, ("ros1", "finite"))
    assert fin["f32"] == 3.4028234663852886e38 and fin["f3"] == [0.0, -1.7976931348623157e308, 1.5]
    assert fin["fs"] == [1.7976931348623157e308] and fin["p"] == {"x": 0.0, "y": 2.0, "z": -1.7976931348623157e308}
    assert json.loads(frames.encode(fin)) == fin  # strict JSON, nothing turned into null
    lit = frames.encode_literal(conv.to_json(m, ("ros1", "literal")))
    assert '"f32":Infinity' in lit and '"f3":[NaN,-Infinity,1.5]' in lit
    null = conv.to_json(m)  # the default stays rosbridge's
    assert null["f32"] is None and null["p"]["x"] is None and null["f3"] == [None, None, 1.5]
    # every replaced value is reported, in every variant
    assert ("bridgetest/AllKinds", "f3[1]") in conv.nonfinite and ("geometry_msgs/Point", "z") in conv.nonfinite
    with pytest.raises(ValueError, match="nonfinite"):
        conv.to_json(m, ("ros1", "zero"))


def test_ros2_variant_writes_sec_nanosec_everywhere(conv):
    m = KINDS(t=genpy.Time(5, 6), d=genpy.Duration(-1, 7), ts=[genpy.Time(1, 2)])
    m.header.stamp = genpy.Time(3, 4)
    out = conv.to_json(m, ("ros2", "null"))
    assert out["header"]["stamp"] == {"sec": 3, "nanosec": 4} and out["t"] == {"sec": 5, "nanosec": 6}
    assert out["d"] == {"sec": -1, "nanosec": 7} and out["ts"] == [{"sec": 1, "nanosec": 2}]
    assert conv.to_json(m)["header"]["stamp"] == {"secs": 3, "nsecs": 4}
    back = conv.from_json(KINDS, json.loads(json.dumps(out)))  # and both forms read back
    assert back.header.stamp == genpy.Time(3, 4) and back.d == genpy.Duration(-1, 7)


def test_contact_from_a_client_that_predates_hands(conv):
    """A Contact frame without `hand` (nor time_to_contact_s), as clients sent before two hands: the missing fields
    are their defaults, and the haptics routing plays it on the default hand's drones."""
    import os

    from dandelion.config import load_yaml
    from dandelion.hands import load_hands
    from dandelion.haptics import (HandRouter, HapticRenderer, Player, RecordingActuator, hand_configs, load_config,
                                   served_from_crazyflies)
    contact = roslib.message.get_message_class("dandelion/Contact")
    m = conv.from_json(contact, {"header": {"frame_id": "world"}, "event": 0, "surface": "wood", "direction": "right",
                                 "hand_velocity": {"x": 0.0, "y": -0.3, "z": 0.0}, "fingers": []})
    assert (m.hand, m.time_to_contact_s, m.surface) == ("", 0.0, "wood")
    root = os.path.join(os.path.dirname(__file__), "..", "..", "config")
    hands = load_hands(os.path.join(root, "hands_2.yaml"))
    cf10 = os.path.join(root, "sim", "crazyflies_10.yaml")
    configs = hand_configs(load_config(os.path.join(root, "haptics.yaml")), hands,
                           served_from_crazyflies(load_yaml(cf10), cf10), cf10)
    act = RecordingActuator(lambda: 0.0)
    router = HandRouter(hands, {n: HapticRenderer(c, Player(act, lambda: 0.0)) for n, c in configs.items()})
    out = router.begin(m.hand, m.surface, direction=m.direction, fingers=list(m.fingers), now=0.0)
    assert out.hand == "right" and [c.drone for c in act.on_commands()] == ["cf1"]   # the right thumb, rank 0
