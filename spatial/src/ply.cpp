#include "insightmap/spatial/ply.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace insightmap::spatial {

namespace {

enum class Type { i8, u8, i16, u16, i32, u32, f32, f64 };

Type parse_type(const std::string& t, const std::string& path) {
  if (t == "char" || t == "int8") return Type::i8;
  if (t == "uchar" || t == "uint8") return Type::u8;
  if (t == "short" || t == "int16") return Type::i16;
  if (t == "ushort" || t == "uint16") return Type::u16;
  if (t == "int" || t == "int32") return Type::i32;
  if (t == "uint" || t == "uint32") return Type::u32;
  if (t == "float" || t == "float32") return Type::f32;
  if (t == "double" || t == "float64") return Type::f64;
  throw std::runtime_error("PLY '" + path + "': unknown property type '" + t + "'");
}

int type_size(Type t) {
  switch (t) {
    case Type::i8: case Type::u8: return 1;
    case Type::i16: case Type::u16: return 2;
    case Type::i32: case Type::u32: case Type::f32: return 4;
    case Type::f64: return 8;
  }
  return 0;
}

struct Property {
  std::string name;
  Type type = Type::f32;
  bool is_list = false;
  Type count_type = Type::u8;
};

struct Element {
  std::string name;
  std::size_t count = 0;
  std::vector<Property> props;
};

enum class Encoding { ascii, little, big };

// Reads values in any of the three encodings; binary values are byte-swapped when needed.
class ValueReader {
 public:
  ValueReader(std::istream& in, Encoding enc, std::string path) : in_(in), enc_(enc), path_(std::move(path)) {}

  double read(Type t) {
    if (enc_ == Encoding::ascii) {
      double v;
      if (!(in_ >> v)) throw std::runtime_error("PLY '" + path_ + "': truncated or malformed ASCII data");
      return v;
    }
    unsigned char buf[8];
    const int n = type_size(t);
    if (!in_.read(reinterpret_cast<char*>(buf), n)) throw std::runtime_error("PLY '" + path_ + "': truncated binary data");
    const bool swap = (enc_ == Encoding::big) == (std::endian::native == std::endian::little);
    if (swap) std::reverse(buf, buf + n);
    switch (t) {
      case Type::i8: { std::int8_t v; std::memcpy(&v, buf, 1); return v; }
      case Type::u8: return buf[0];
      case Type::i16: { std::int16_t v; std::memcpy(&v, buf, 2); return v; }
      case Type::u16: { std::uint16_t v; std::memcpy(&v, buf, 2); return v; }
      case Type::i32: { std::int32_t v; std::memcpy(&v, buf, 4); return v; }
      case Type::u32: { std::uint32_t v; std::memcpy(&v, buf, 4); return v; }
      case Type::f32: { float v; std::memcpy(&v, buf, 4); return v; }
      case Type::f64: { double v; std::memcpy(&v, buf, 8); return v; }
    }
    return 0;
  }

 private:
  std::istream& in_;
  Encoding enc_;
  std::string path_;
};

bool is_instance_name(const std::string& n) {
  return n == "instance_id" || n == "objectId" || n == "object_id" || n == "label" || n == "instance";
}

std::uint8_t to_u8(double v, Type t) {
  if (t == Type::f32 || t == Type::f64) v *= 255.0;  // float colours are 0..1
  return static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L));
}

// A list length or index read as a double (any PLY type may carry it): checked to be a whole
// number in [0, limit] before any cast, so hostile values are errors, not undefined behaviour.
long checked_whole(double v, double limit, const std::string& path, const std::string& what) {
  if (!(v >= 0.0 && v <= limit) || v != std::floor(v)) {
    std::ostringstream os;
    os << "PLY '" << path << "': " << what << " " << v << " is not a whole number in 0.." << static_cast<long>(limit);
    throw std::runtime_error(os.str());
  }
  return static_cast<long>(v);
}

// The fewest bytes one element of `e` can occupy: its binary sizes, or for ASCII one digit and
// one separator per value (the file's last value may lack it). A header whose counts need more than the file holds is rejected
// before anything is sized by those counts.
std::size_t min_element_bytes(const Element& e, Encoding enc) {
  std::size_t b = 0;
  for (const Property& p : e.props)
    b += enc == Encoding::ascii ? 2 : static_cast<std::size_t>(type_size(p.is_list ? p.count_type : p.type));
  return std::max<std::size_t>(b, 1);
}

}  // namespace

void read_ply(const std::string& path, Scene& scene) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open PLY '" + path + "'");
  std::string line;
  std::getline(in, line);
  if (line.rfind("ply", 0) != 0) throw std::runtime_error("'" + path + "' is not a PLY file (no 'ply' magic)");
  Encoding enc = Encoding::ascii;
  bool have_format = false;
  std::vector<Element> elements;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    if (kw == "end_header") break;
    if (kw == "comment" || kw == "obj_info" || kw.empty()) continue;
    if (kw == "format") {
      std::string f;
      ls >> f;
      if (f == "ascii") enc = Encoding::ascii;
      else if (f == "binary_little_endian") enc = Encoding::little;
      else if (f == "binary_big_endian") enc = Encoding::big;
      else throw std::runtime_error("PLY '" + path + "': unknown format '" + f + "'");
      have_format = true;
    } else if (kw == "element") {
      Element e;
      ls >> e.name >> e.count;
      if (!ls) throw std::runtime_error("PLY '" + path + "': malformed line '" + line + "'");
      elements.push_back(e);
    } else if (kw == "property") {
      if (elements.empty()) throw std::runtime_error("PLY '" + path + "': property before any element");
      Property p;
      std::string t;
      ls >> t;
      if (t == "list") {
        std::string ct, vt;
        ls >> ct >> vt >> p.name;
        p.is_list = true;
        p.count_type = parse_type(ct, path);
        p.type = parse_type(vt, path);
      } else {
        ls >> p.name;
        p.type = parse_type(t, path);
      }
      if (!ls) throw std::runtime_error("PLY '" + path + "': malformed line '" + line + "'");
      elements.back().props.push_back(p);
    } else {
      throw std::runtime_error("PLY '" + path + "': unknown header keyword '" + kw + "'");
    }
  }
  if (!have_format) throw std::runtime_error("PLY '" + path + "': header has no format line");
  if (line != "end_header") throw std::runtime_error("PLY '" + path + "': header has no end_header");

  {
    const std::streampos here = in.tellg();
    in.seekg(0, std::ios::end);
    const auto left = static_cast<std::size_t>(std::max<std::streamoff>(in.tellg() - here, 0));
    in.seekg(here);
    for (const Element& e : elements) {
      const std::size_t each = min_element_bytes(e, enc);
      if (e.count > (left + 1) / each) {  // + 1: the file's last ASCII value needs no separator
        throw std::runtime_error("PLY '" + path + "': truncated: element '" + e.name + "' declares " +
                                 std::to_string(e.count) + " entries of at least " + std::to_string(each) +
                                 " bytes, but only " + std::to_string(left) + " bytes follow the header");
      }
    }
  }
  scene.vertices.clear();
  scene.colours.clear();
  scene.triangles.clear();
  scene.face_instance.clear();
  ValueReader rd(in, enc, path);
  bool seen_vertex = false;
  for (const Element& e : elements) {
    if (e.name == "vertex") {
      // A second vertex element would replace the vertices that earlier faces were checked against.
      if (seen_vertex) throw std::runtime_error("PLY '" + path + "': more than one vertex element");
      seen_vertex = true;
      int ix = -1, iy = -1, iz = -1, ir = -1, ig = -1, ib = -1;
      for (int k = 0; k < static_cast<int>(e.props.size()); ++k) {
        const auto& n = e.props[k].name;
        if (e.props[k].is_list) continue;
        if (n == "x") ix = k;
        else if (n == "y") iy = k;
        else if (n == "z") iz = k;
        else if (n == "red" || n == "r") ir = k;
        else if (n == "green" || n == "g") ig = k;
        else if (n == "blue" || n == "b") ib = k;
      }
      if (ix < 0 || iy < 0 || iz < 0) throw std::runtime_error("PLY '" + path + "': vertex element lacks x/y/z");
      scene.vertices.resize(e.count);
      scene.colours.assign(e.count, Rgb8{255, 255, 255});
      std::vector<double> vals(e.props.size());
      for (std::size_t i = 0; i < e.count; ++i) {
        for (std::size_t k = 0; k < e.props.size(); ++k) {
          const Property& p = e.props[k];
          if (p.is_list) {
            const long n = checked_whole(rd.read(p.count_type), 1 << 16, path, "vertex list size");
            for (long m = 0; m < n; ++m) rd.read(p.type);
            vals[k] = 0;
          } else {
            vals[k] = rd.read(p.type);
          }
        }
        scene.vertices[i] = Eigen::Vector3f(static_cast<float>(vals[ix]), static_cast<float>(vals[iy]),
                                            static_cast<float>(vals[iz]));
        if (ir >= 0 && ig >= 0 && ib >= 0) {
          scene.colours[i] = {to_u8(vals[ir], e.props[ir].type), to_u8(vals[ig], e.props[ig].type),
                              to_u8(vals[ib], e.props[ib].type)};
        }
      }
    } else if (e.name == "face") {
      if (!seen_vertex) throw std::runtime_error("PLY '" + path + "': face element before vertex element");
      int il = -1, iinst = -1;
      for (int k = 0; k < static_cast<int>(e.props.size()); ++k) {
        const auto& n = e.props[k].name;
        if (e.props[k].is_list && (n == "vertex_indices" || n == "vertex_index")) il = k;
        else if (!e.props[k].is_list && is_instance_name(n)) iinst = k;
      }
      if (il < 0) throw std::runtime_error("PLY '" + path + "': face element lacks vertex_indices");
      scene.triangles.reserve(e.count);
      scene.face_instance.reserve(e.count);
      std::vector<int> poly;
      const long nv = static_cast<long>(scene.vertices.size());
      for (std::size_t i = 0; i < e.count; ++i) {
        std::int32_t inst = 0;
        poly.clear();
        for (std::size_t k = 0; k < e.props.size(); ++k) {
          const Property& p = e.props[k];
          if (p.is_list) {
            const std::string face = "face " + std::to_string(i);
            const long n = checked_whole(rd.read(p.count_type), 1 << 16, path, face + " list size");
            for (long m = 0; m < n; ++m) {
              const double v = rd.read(p.type);
              if (static_cast<int>(k) == il) {
                if (!(v >= 0.0 && v < static_cast<double>(nv))) {
                  std::ostringstream os;
                  os << "PLY '" << path << "': " << face << " references vertex " << v << " of " << nv;
                  throw std::runtime_error(os.str());
                }
                poly.push_back(static_cast<int>(v));
              }
            }
          } else {
            const double v = rd.read(p.type);
            if (static_cast<int>(k) == iinst) {
              if (!(std::fabs(v) <= 2147483647.0)) {
                std::ostringstream os;
                os << "PLY '" << path << "': face " << i << " has instance id " << v << " outside int32";
                throw std::runtime_error(os.str());
              }
              inst = static_cast<std::int32_t>(v);
            }
          }
        }
        if (poly.size() < 3) continue;  // degenerate faces carry no surface
        for (std::size_t m = 1; m + 1 < poly.size(); ++m) {
          scene.triangles.emplace_back(poly[0], poly[m], poly[m + 1]);
          scene.face_instance.push_back(inst);
        }
      }
    } else {
      // Unknown element: read and drop its values.
      for (std::size_t i = 0; i < e.count; ++i) {
        for (const Property& p : e.props) {
          if (p.is_list) {
            const long n = checked_whole(rd.read(p.count_type), 1 << 16, path, "'" + e.name + "' list size");
            for (long m = 0; m < n; ++m) rd.read(p.type);
          } else {
            rd.read(p.type);
          }
        }
      }
    }
  }
  if (!seen_vertex) throw std::runtime_error("PLY '" + path + "': no vertex element");
}

void write_ply(const std::string& path, const Scene& s, PlyFormat format) {
  if (s.colours.size() != s.vertices.size() || s.face_instance.size() != s.triangles.size()) {
    throw std::invalid_argument("write_ply '" + path + "': scene '" + s.id + "' has inconsistent array sizes");
  }
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw std::runtime_error("cannot write '" + tmp + "'");
    const bool bin = format == PlyFormat::binary_little_endian;
    out << "ply\nformat " << (bin ? "binary_little_endian" : "ascii") << " 1.0\n"
        << "comment insightmap scene " << s.id << " (world frame: z up, metres)\n"
        << "element vertex " << s.vertices.size() << "\n"
        << "property float x\nproperty float y\nproperty float z\n"
        << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        << "element face " << s.triangles.size() << "\n"
        << "property list uchar int vertex_indices\nproperty int instance_id\nend_header\n";
    static_assert(std::endian::native == std::endian::little, "binary PLY writer assumes a little-endian host");
    if (bin) {
      std::vector<char> buf;
      buf.reserve(s.vertices.size() * 15 + s.triangles.size() * 17);
      auto put = [&](const void* p, std::size_t n) {
        const char* c = static_cast<const char*>(p);
        buf.insert(buf.end(), c, c + n);
      };
      for (std::size_t i = 0; i < s.vertices.size(); ++i) {
        put(s.vertices[i].data(), 12);
        put(s.colours[i].data(), 3);
      }
      for (std::size_t i = 0; i < s.triangles.size(); ++i) {
        const std::uint8_t three = 3;
        put(&three, 1);
        const std::int32_t idx[3] = {s.triangles[i][0], s.triangles[i][1], s.triangles[i][2]};
        put(idx, 12);
        put(&s.face_instance[i], 4);
      }
      out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
    } else {
      out.precision(9);  // float round trip
      for (std::size_t i = 0; i < s.vertices.size(); ++i) {
        out << s.vertices[i].x() << ' ' << s.vertices[i].y() << ' ' << s.vertices[i].z() << ' '
            << int(s.colours[i][0]) << ' ' << int(s.colours[i][1]) << ' ' << int(s.colours[i][2]) << '\n';
      }
      for (std::size_t i = 0; i < s.triangles.size(); ++i) {
        out << "3 " << s.triangles[i][0] << ' ' << s.triangles[i][1] << ' ' << s.triangles[i][2] << ' '
            << s.face_instance[i] << '\n';
      }
    }
    if (!out.flush()) throw std::runtime_error("write failed for '" + tmp + "'");
  }
  std::filesystem::rename(tmp, path);
}

std::optional<Eigen::Matrix4f> read_scannet_axis_alignment(const std::string& txt_path) {
  std::ifstream in(txt_path);
  if (!in) throw std::runtime_error("cannot open ScanNet metadata '" + txt_path + "'");
  std::string line;
  while (std::getline(in, line)) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) continue;
    std::string key = line.substr(0, eq);
    key.erase(std::remove_if(key.begin(), key.end(), [](unsigned char c) { return std::isspace(c); }), key.end());
    if (key != "axisAlignment") continue;
    std::istringstream vs(line.substr(eq + 1));
    Eigen::Matrix4f M;
    for (int i = 0; i < 16; ++i) {
      float v;
      if (!(vs >> v)) {
        throw std::runtime_error("ScanNet metadata '" + txt_path + "': axisAlignment has " + std::to_string(i) +
                                 " numbers, need 16");
      }
      M(i / 4, i % 4) = v;  // row-major in the file
    }
    std::string extra;
    if (vs >> extra) throw std::runtime_error("ScanNet metadata '" + txt_path + "': axisAlignment has more than 16 numbers");
    return M;
  }
  return std::nullopt;
}

Scene load_scannet_scene(const std::string& ply_path, const std::string& txt_path) {
  Scene s;
  read_ply(ply_path, s);
  std::string stem = std::filesystem::path(ply_path).filename().string();
  const auto vh = stem.find("_vh");
  s.id = vh != std::string::npos ? stem.substr(0, vh) : std::filesystem::path(ply_path).stem().string();
  if (!txt_path.empty()) {
    if (auto M = read_scannet_axis_alignment(txt_path)) {
      const Eigen::Matrix3f R = M->topLeftCorner<3, 3>();
      const Eigen::Vector3f t = M->topRightCorner<3, 1>();
      for (auto& v : s.vertices) v = R * v + t;
    }
  }
  if (s.vertices.empty()) throw std::runtime_error("ScanNet mesh '" + ply_path + "' has no vertices");
  std::vector<float> zs;
  zs.reserve(s.vertices.size());
  for (const auto& v : s.vertices) zs.push_back(v.z());
  const std::size_t k = zs.size() * 2 / 100;
  std::nth_element(zs.begin(), zs.begin() + static_cast<long>(k), zs.end());
  Floor f;
  f.z = zs[k];
  f.height = s.bounds().max().z() - f.z;
  s.floors.push_back(f);
  s.validate();
  return s;
}

}  // namespace insightmap::spatial
