// The ROS 2 message types of protocol/ros2/*.idl conform to ROS 2's own .msg files.
//
// Nothing here restates a definition: the .msg files (tests/data/ros2, unchanged copies of ROS 2's)
// are parsed, and so is the IDL fastddsgen compiles. Three checks per type:
//   1. the DDS type name of the generated PubSubType (what goes on the wire and must match a ROS 2
//      node's) is pkg::msg::dds_::Name_;
//   2. the IDL struct has the .msg's fields: same names, same order, the IDL type of each ROS type
//      (rosidl's mapping: float64 -> double, uint32 -> unsigned long, uint8 -> octet, T[N] -> T x[N],
//      T[] -> sequence<T>, pkg/Name -> pkg::msg::Name);
//   3. the generated C++ type has that layout on the wire: CDR bytes written from the parsed .msg
//      alone (every field a distinct value, sequences of 2) deserialize into the generated type and
//      serialize back to the same bytes. A wrong width, array length or field order of different
//      types would shift the bytes; a swap of two same-typed fields is what check 2 catches.
// Why not the TypeObject (fastddsgen -typeobject): fastddsgen 2.3.0 registers every TypeObject
// under the bare struct name ("Image", not sensor_msgs::msg::dds_::Image_ nor even
// sensor_msgs::msg::Image), so it cannot check the ROS name, and two packages' types of one bare
// name would collide in the factory.
#include "insightmap/ros2/builtin_interfacesPubSubTypes.h"
#include "insightmap/ros2/geometry_msgsPubSubTypes.h"
#include "insightmap/ros2/nav_msgsPubSubTypes.h"
#include "insightmap/ros2/sensor_msgsPubSubTypes.h"
#include "insightmap/ros2/std_msgsPubSubTypes.h"

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

// One field of a message: its element type, name and array shape.
struct Field {
  std::string type;  // .msg: "float64", "geometry_msgs/Pose"; IDL: "double", "geometry_msgs::msg::Pose"
  std::string name;
  long array = 0;    // 0: scalar; > 0: fixed length; -1: unbounded sequence
  bool operator==(const Field& o) const { return type == o.type && name == o.name && array == o.array; }
};
std::ostream& operator<<(std::ostream& os, const Field& f) {
  os << f.type;
  if (f.array > 0) os << '[' << f.array << ']';
  if (f.array < 0) os << "[]";
  return os << ' ' << f.name;
}
using Definitions = std::map<std::string, std::vector<Field>>;  // "pkg/Name" -> fields

// ---- .msg parser: "<type> <name> [default]" per line, '#' comments, constants "TYPE NAME=VALUE" ----
std::vector<Field> parse_msg(const fs::path& path, const std::string& pkg) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  std::vector<Field> out;
  std::string line;
  while (std::getline(in, line)) {
    line = line.substr(0, line.find('#'));
    std::istringstream s(line);
    std::string type, name;
    if (!(s >> type)) continue;
    if (!(s >> name)) throw std::runtime_error(path.string() + ": a type without a name: '" + line + "'");
    if (name.find('=') != std::string::npos || line.find('=') != std::string::npos) continue;  // a constant
    Field f;
    f.name = name;
    const auto br = type.find('[');
    if (br != std::string::npos) {
      const std::string dim = type.substr(br + 1, type.size() - br - 2);
      if (type.back() != ']' || dim.rfind("<=", 0) == 0) throw std::runtime_error(path.string() + ": unsupported array " + type);
      f.array = dim.empty() ? -1 : std::stol(dim);
      type = type.substr(0, br);
    }
    static const std::set<std::string> primitives{"bool",   "byte",  "char",   "float32", "float64", "int8",
                                                  "uint8",  "int16", "uint16", "int32",   "uint32",  "int64",
                                                  "uint64", "string"};
    if (!primitives.count(type) && type.find('/') == std::string::npos) type = pkg + "/" + type;  // same package
    f.type = type;
    out.push_back(f);
  }
  return out;
}

Definitions parse_msg_tree(const fs::path& root) {
  Definitions defs;
  for (const auto& pkg : fs::directory_iterator(root)) {
    if (!fs::is_directory(pkg.path() / "msg")) continue;
    for (const auto& f : fs::directory_iterator(pkg.path() / "msg"))
      if (f.path().extension() == ".msg") {
        const std::string p = pkg.path().filename().string();
        defs[p + "/" + f.path().stem().string()] = parse_msg(f.path(), p);
      }
  }
  return defs;
}

// ---- IDL parser for protocol/ros2's subset: modules, structs, "type name;" / "type name[N];" ----
Definitions parse_idl(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  std::string text, line;
  while (std::getline(in, line)) {
    line = line.substr(0, line.find("//"));
    if (!line.empty() && line.find_first_not_of(" \t") != std::string::npos && line[line.find_first_not_of(" \t")] == '#')
      continue;  // preprocessor
    text += line + "\n";
  }
  // Tokens: identifiers (with ::), numbers, and single punctuation.
  std::vector<std::string> tok;
  for (std::size_t i = 0; i < text.size();) {
    const char c = text[i];
    if (std::isspace(static_cast<unsigned char>(c))) {
      ++i;
    } else if (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == ':') {
      std::size_t j = i;
      while (j < text.size() && (std::isalnum(static_cast<unsigned char>(text[j])) || text[j] == '_' || text[j] == ':')) ++j;
      tok.push_back(text.substr(i, j - i));
      i = j;
    } else {
      tok.emplace_back(1, c);
      ++i;
    }
  }
  Definitions defs;
  std::vector<std::string> modules;
  std::vector<bool> scope_is_module;
  for (std::size_t i = 0; i < tok.size(); ++i) {
    if (tok[i] == "module") {
      modules.push_back(tok.at(i + 1));
      scope_is_module.push_back(true);
      i += 2;  // name, '{'
    } else if (tok[i] == "}") {
      if (!scope_is_module.empty() && scope_is_module.back()) modules.pop_back();
      scope_is_module.pop_back();
      if (i + 1 < tok.size() && tok[i + 1] == ";") ++i;
    } else if (tok[i] == "struct") {
      if (modules.size() != 2 || modules[1] != "msg") throw std::runtime_error(path.string() + ": struct outside pkg::msg");
      const std::string key = modules[0] + "/" + tok.at(i + 1);
      auto& fields = defs[key];
      i += 3;  // name, '{'
      while (tok.at(i) != "}") {
        Field f;
        if (tok[i] == "sequence") {  // sequence < T >
          f.type = tok.at(i + 2);
          f.array = -1;
          i += 4;
        } else if (tok[i] == "unsigned") {
          f.type = "unsigned " + tok.at(i + 1);
          i += 2;
          if (tok[i] == "long") f.type += " long", ++i;  // unsigned long long
        } else {
          f.type = tok[i++];
          if (f.type == "long" && tok[i] == "long") f.type += " long", ++i;
        }
        f.name = tok.at(i++);
        if (tok.at(i) == "[") {
          f.array = std::stol(tok.at(i + 1));
          i += 3;
        }
        if (tok.at(i) != ";") throw std::runtime_error(path.string() + ": expected ';' after " + key + "." + f.name);
        ++i;
        fields.push_back(f);
      }
      ++i;  // ';' after '}'
    }
  }
  return defs;
}

// rosidl's mapping of a .msg field to the IDL it generates (rosidl_adapter's msg2idl).
Field to_idl(const Field& msg) {
  static const std::map<std::string, std::string> primitive{
      {"bool", "boolean"},           {"byte", "octet"},     {"char", "uint8"},         {"float32", "float"},
      {"float64", "double"},         {"int8", "int8"},      {"uint8", "octet"},        {"int16", "short"},
      {"uint16", "unsigned short"},  {"int32", "long"},     {"uint32", "unsigned long"}, {"int64", "long long"},
      {"uint64", "unsigned long long"}, {"string", "string"}};
  Field f = msg;
  const auto it = primitive.find(msg.type);
  if (it != primitive.end()) {
    f.type = it->second;
  } else {
    const auto slash = msg.type.find('/');
    f.type = msg.type.substr(0, slash) + "::msg::" + msg.type.substr(slash + 1);
  }
  return f;
}

// The generated types, by ROS name. Only the list of types is here; their contents come from the
// files above.
std::map<std::string, std::function<std::unique_ptr<eprosima::fastdds::dds::TopicDataType>()>> generated_types() {
  using eprosima::fastdds::dds::TopicDataType;
  std::map<std::string, std::function<std::unique_ptr<TopicDataType>()>> m;
#define IM_ROS2_TYPE(pkg, Name) \
  m[#pkg "/" #Name] = [] { return std::unique_ptr<TopicDataType>(new pkg::msg::Name##PubSubType()); }
  IM_ROS2_TYPE(builtin_interfaces, Time);
  IM_ROS2_TYPE(std_msgs, Header);
  IM_ROS2_TYPE(std_msgs, String);
  IM_ROS2_TYPE(geometry_msgs, Point);
  IM_ROS2_TYPE(geometry_msgs, Quaternion);
  IM_ROS2_TYPE(geometry_msgs, Pose);
  IM_ROS2_TYPE(geometry_msgs, PoseStamped);
  IM_ROS2_TYPE(geometry_msgs, PoseWithCovariance);
  IM_ROS2_TYPE(geometry_msgs, Vector3);
  IM_ROS2_TYPE(geometry_msgs, Twist);
  IM_ROS2_TYPE(geometry_msgs, TwistWithCovariance);
  IM_ROS2_TYPE(nav_msgs, Odometry);
  IM_ROS2_TYPE(sensor_msgs, Image);
  IM_ROS2_TYPE(sensor_msgs, RegionOfInterest);
  IM_ROS2_TYPE(sensor_msgs, CameraInfo);
#undef IM_ROS2_TYPE
  return m;
}

// Writes a sample of `type` from its .msg definition alone: every primitive a distinct value.
void write_sample(eprosima::fastcdr::Cdr& cdr, const Definitions& defs, const std::string& type, std::uint32_t& n) {
  auto one = [&](const std::string& t) {
    ++n;
    if (t == "float64") cdr.serialize(static_cast<double>(n) + 0.25);
    else if (t == "float32") cdr.serialize(static_cast<float>(n) + 0.5f);
    else if (t == "int32") cdr.serialize(-static_cast<std::int32_t>(n));
    else if (t == "uint32") cdr.serialize(n * 7u);
    else if (t == "int64") cdr.serialize(-static_cast<std::int64_t>(n) * 1000);
    else if (t == "uint64") cdr.serialize(static_cast<std::uint64_t>(n) * 1000);
    else if (t == "int16") cdr.serialize(static_cast<std::int16_t>(-static_cast<int>(n)));
    else if (t == "uint16") cdr.serialize(static_cast<std::uint16_t>(n));
    else if (t == "uint8" || t == "byte" || t == "char" || t == "int8") cdr.serialize(static_cast<std::uint8_t>(n % 250 + 1));
    else if (t == "bool") cdr.serialize(n % 2 == 1);
    else if (t == "string") cdr.serialize(std::to_string(n).append(1, 's'));
    else write_sample(cdr, defs, t, n);
  };
  const auto it = defs.find(type);
  if (it == defs.end()) throw std::runtime_error("no .msg for " + type);
  for (const Field& f : it->second) {
    if (f.array == 0) {
      one(f.type);
    } else {
      const long count = f.array > 0 ? f.array : 2;
      if (f.array < 0) cdr.serialize(static_cast<std::uint32_t>(count));
      for (long i = 0; i < count; ++i) one(f.type);
    }
  }
}

const fs::path kMsgRoot = fs::path(INSIGHTMAP_TEST_DATA) / "ros2";
const fs::path kIdlDir = fs::path(INSIGHTMAP_SOURCE_DIR) / "protocol" / "ros2";

Definitions all_idl() {
  Definitions defs;
  for (const auto& f : fs::directory_iterator(kIdlDir))
    if (f.path().extension() == ".idl")
      for (auto& [k, v] : parse_idl(f.path())) {
        if (defs.count(k)) throw std::runtime_error(k + " defined twice in " + kIdlDir.string());
        defs[k] = v;
      }
  return defs;
}

}  // namespace

TEST(Ros2Types, EveryMsgHasAnIdlStructAndAGeneratedType) {
  const Definitions msgs = parse_msg_tree(kMsgRoot), idl = all_idl();
  const auto gen = generated_types();
  ASSERT_GE(msgs.size(), 15u);
  std::set<std::string> a, b, c;
  for (const auto& [k, v] : msgs) a.insert(k);
  for (const auto& [k, v] : idl) b.insert(k);
  for (const auto& [k, v] : gen) c.insert(k);
  EXPECT_EQ(a, b) << "the .msg files of tests/data/ros2 and the structs of protocol/ros2/*.idl differ";
  EXPECT_EQ(a, c) << "a type without a generated PubSubType in this test's list (or the reverse)";
}

TEST(Ros2Types, DdsTypeNamesFollowTheRos2Convention) {
  for (const auto& [key, make] : generated_types()) {
    const auto slash = key.find('/');
    const std::string expect = key.substr(0, slash) + "::msg::dds_::" + key.substr(slash + 1) + "_";
    EXPECT_EQ(make()->getName(), expect) << key;
  }
}

TEST(Ros2Types, IdlFieldsMatchTheMsgFilesInOrder) {
  const Definitions msgs = parse_msg_tree(kMsgRoot), idl = all_idl();
  for (const auto& [key, fields] : msgs) {
    const auto it = idl.find(key);
    ASSERT_NE(it, idl.end()) << key;
    ASSERT_EQ(it->second.size(), fields.size()) << key << ": field count";
    for (std::size_t i = 0; i < fields.size(); ++i)
      EXPECT_EQ(it->second[i], to_idl(fields[i])) << key << " field " << i << " (.msg: " << fields[i] << ")";
  }
}

TEST(Ros2Types, GeneratedTypesHaveTheMsgLayoutOnTheWire) {
  const Definitions msgs = parse_msg_tree(kMsgRoot);
  for (const auto& [key, make] : generated_types()) {
    std::vector<char> buf(1 << 16);
    eprosima::fastcdr::FastBuffer fb(buf.data(), buf.size());
    eprosima::fastcdr::Cdr cdr(fb, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN, eprosima::fastcdr::Cdr::DDS_CDR);
    cdr.serialize_encapsulation();
    std::uint32_t n = 0;
    write_sample(cdr, msgs, key, n);
    const auto len = static_cast<std::uint32_t>(cdr.getSerializedDataLength());

    auto type = make();
    eprosima::fastrtps::rtps::SerializedPayload_t in(len);
    std::memcpy(in.data, buf.data(), len);
    in.length = len;
    void* data = type->createData();
    ASSERT_TRUE(type->deserialize(&in, data)) << key;
    const std::uint32_t size = type->getSerializedSizeProvider(data)();
    eprosima::fastrtps::rtps::SerializedPayload_t out(std::max(size, len) + 64);
    ASSERT_TRUE(type->serialize(data, &out)) << key;
    type->deleteData(data);
    ASSERT_EQ(out.length, in.length) << key << ": the generated type reads a different layout";
    EXPECT_EQ(std::memcmp(out.data, in.data, len), 0) << key << ": bytes differ after a round trip";
  }
}
