// insightmap-map-sheet: contact sheets of maps, zoomed with nearest-neighbour so each map pixel
// stays visible (docs/spatial-fusion.md "Legibility at ViT patch scale").
//
//   maps --row LABEL=PATH ... --out sheet.png [--n 6] [--zoom 4]
//       One row per --row: PATH is a corpus directory (its first n navigation input maps) or a PNG
//       file (one tile). Tiles are zoomed to `zoom` times the largest map side of the sheet.
//   vae --checkpoint DIR --corpus DIR --out sheet.png [--n 8] [--size S] [--zoom 4] [--json]
//       Encodes and decodes the first n navigation input maps of the corpus with the checkpoint's
//       VAE (DIR/config.json + DIR/ae.safetensors; posterior mean, as serving does) at S x S
//       (default: DIR/task.json map_vae, else 64). Row 1: inputs as the VAE sees
//       them; row 2: reconstructions; row 3: |difference| x4. Prints the per-image MSE in [-1, 1]
//       units (the VAE training loss' scale) and their mean.
// Bad input: one line on stderr naming the value, exit 1.
#include "insightmap/data/shard.hpp"
#include "insightmap/model/config.hpp"
#include "insightmap/model/vae.hpp"
#include "insightmap/tasks/config.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;
using namespace insightmap;

// The first n navigation input maps of a corpus, in corpus order.
std::vector<cv::Mat> corpus_maps(const std::string& dir, int n) {
  const data::Dataset ds(dir);
  std::vector<cv::Mat> out;
  for (std::size_t i : ds.indices_of(tasks::TaskKind::navigation)) {
    if (static_cast<int>(out.size()) >= n) break;
    out.push_back(ds.get(i).map.rgb);
  }
  if (out.empty()) throw std::runtime_error("corpus '" + dir + "' has no navigation examples");
  return out;
}

cv::Mat read_rgb(const std::string& path) {
  cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  if (bgr.empty()) throw std::runtime_error("cannot read image '" + path + "'");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

void write_rgb(const std::string& path, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  if (!cv::imwrite(path, bgr)) throw std::runtime_error("cannot write '" + path + "'");
}

struct Row {
  std::string label;
  std::vector<cv::Mat> tiles;
};

// Rows of tiles, each tile zoomed (nearest) into a cell x cell square, a caption column on the left.
cv::Mat grid(const std::vector<Row>& rows, int cell) {
  const int caption_w = 150, gap = 6;
  std::size_t cols = 0;
  for (const Row& r : rows) cols = std::max(cols, r.tiles.size());
  const int W = caption_w + static_cast<int>(cols) * (cell + gap) + gap;
  const int H = static_cast<int>(rows.size()) * (cell + gap) + gap;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(90, 90, 90));
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const int y = gap + static_cast<int>(r) * (cell + gap);
    cv::putText(img, rows[r].label, cv::Point(6, y + cell / 2), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(255, 255, 255), 1, cv::LINE_8);
    for (std::size_t c = 0; c < rows[r].tiles.size(); ++c) {
      cv::Mat z;
      cv::resize(rows[r].tiles[c], z, cv::Size(cell, cell), 0, 0, cv::INTER_NEAREST);
      z.copyTo(img(cv::Rect(caption_w + gap + static_cast<int>(c) * (cell + gap), y, cell, cell)));
    }
  }
  return img;
}

int cmd_maps(const std::vector<std::string>& specs, const std::string& out, int n, int zoom) {
  if (n < 1 || n > 64) throw std::invalid_argument("--n " + std::to_string(n) + " is not in 1..64");
  if (zoom < 1 || zoom > 16) throw std::invalid_argument("--zoom " + std::to_string(zoom) + " is not in 1..16");
  std::vector<Row> rows;
  int side = 0;
  for (const std::string& s : specs) {
    const std::size_t eq = s.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == s.size())
      throw std::invalid_argument("--row '" + s + "' is not LABEL=PATH");
    Row r;
    r.label = s.substr(0, eq);
    const std::string path = s.substr(eq + 1);
    if (fs::is_directory(path)) r.tiles = corpus_maps(path, n);
    else r.tiles = {read_rgb(path)};
    for (const cv::Mat& t : r.tiles) side = std::max(side, std::max(t.cols, t.rows));
    rows.push_back(std::move(r));
  }
  // Small maps are zoomed `zoom` times; larger ones are shown at least at their own size.
  const int cell = std::max(side, 128 * zoom / 2);
  write_rgb(out, grid(rows, std::min(cell, 512)));
  std::printf("wrote %s (%zu rows)\n", out.c_str(), rows.size());
  return 0;
}

cv::Mat chw_to_rgb(const std::vector<float>& chw, int H, int W) {
  cv::Mat rgb(H, W, CV_8UC3);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float v = (chw[(static_cast<std::size_t>(c) * H + y) * W + x] + 1.0f) * 127.5f;
        rgb.ptr<std::uint8_t>(y)[3 * x + c] = static_cast<std::uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
      }
    }
  }
  return rgb;
}

int cmd_vae(const std::string& ckpt, const std::string& corpus, const std::string& out, int n, int size, int zoom,
            bool json) {
  if (n < 1 || n > 64) throw std::invalid_argument("--n " + std::to_string(n) + " is not in 1..64");
  if (zoom < 1 || zoom > 16) throw std::invalid_argument("--zoom " + std::to_string(zoom) + " is not in 1..16");
  const model::BagelConfig cfg = model::BagelConfig::load((fs::path(ckpt) / "config.json").string());
  model::Vae vae(cfg.vae);
  vae.load((fs::path(ckpt) / "ae.safetensors").string());
  if (size <= 0) {
    const fs::path task = fs::path(ckpt) / "task.json";
    if (fs::exists(task)) {
      std::ifstream f(task);
      size = tasks::task_config_from_json(nlohmann::json::parse(f)).map_vae.width;
    } else {
      size = 64;  // the embedded model's map_vae
    }
  }
  const int ds = vae.downsample();
  if (size < ds || size % ds != 0)
    throw std::invalid_argument("--size " + std::to_string(size) + " is not a positive multiple of the VAE downsample " +
                                std::to_string(ds));
  Row in_row{"input " + std::to_string(size) + "px", {}}, rec_row{"reconstruction", {}}, diff_row{"|diff| x4", {}};
  std::vector<double> mse;
  for (const cv::Mat& m : corpus_maps(corpus, n)) {
    cv::Mat x;
    if (m.cols == size && m.rows == size) x = m;
    else cv::resize(m, x, cv::Size(size, size), 0, 0, cv::INTER_AREA);  // as the layout resizes
    const std::vector<float> chw = tasks::rgb_to_chw(x);
    const int h = size / ds;
    const std::vector<float> eps(static_cast<std::size_t>(cfg.vae.z_channels) * h * h, 0.0f);  // posterior mean
    const model::VaeEncoding e = vae.encode(chw, size, size, eps);
    const std::vector<float> y = vae.decode(e.latent, e.h, e.w);
    double s = 0.0;
    for (std::size_t i = 0; i < chw.size(); ++i) s += (y[i] - chw[i]) * static_cast<double>(y[i] - chw[i]);
    mse.push_back(s / static_cast<double>(chw.size()));
    const cv::Mat r = chw_to_rgb(y, size, size);
    cv::Mat d;
    cv::absdiff(x, r, d);
    in_row.tiles.push_back(x);
    rec_row.tiles.push_back(r);
    diff_row.tiles.push_back(cv::min(d * 4, 255));
  }
  write_rgb(out, grid({in_row, rec_row, diff_row}, std::min(512, size * zoom)));
  double mean = 0.0;
  for (double v : mse) mean += v / static_cast<double>(mse.size());
  if (json) {
    std::cout << nlohmann::json{{"checkpoint", ckpt}, {"corpus", corpus}, {"size", size}, {"mse", mse}, {"mean_mse", mean}}
                     .dump()
              << "\n";
  } else {
    for (std::size_t i = 0; i < mse.size(); ++i) std::printf("map %zu  mse %.4f\n", i, mse[i]);
    std::printf("mean mse %.4f over %zu maps at %d px; wrote %s\n", mean, mse.size(), size, out.c_str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"insightmap-map-sheet: PNG contact sheets of maps (legibility) and of VAE reconstructions"};
  app.require_subcommand(1);
  std::vector<std::string> rows;
  std::string out, ckpt, corpus;
  int n = 6, zoom = 4, size = 0;
  bool json = false;
  auto* maps = app.add_subcommand("maps", "rows of maps from corpora (first n navigation maps) or PNG files");
  maps->add_option("--row", rows, "LABEL=PATH (corpus directory or PNG); repeatable")->required();
  maps->add_option("--out", out, "PNG path")->required();
  maps->add_option("--n", n, "maps per corpus row")->capture_default_str();
  maps->add_option("--zoom", zoom, "nearest-neighbour zoom of a 64-128 px map")->capture_default_str();
  auto* vae = app.add_subcommand("vae", "VAE encode+decode of corpus maps: input / reconstruction / difference");
  vae->add_option("--checkpoint", ckpt, "directory with config.json and ae.safetensors")->required();
  vae->add_option("--corpus", corpus, "corpus directory")->required();
  vae->add_option("--out", out, "PNG path")->required();
  vae->add_option("--n", n, "maps")->capture_default_str();
  vae->add_option("--size", size, "VAE input side (0: checkpoint task.json map_vae)")->capture_default_str();
  vae->add_option("--zoom", zoom, "nearest-neighbour zoom")->capture_default_str();
  vae->add_flag("--json", json, "one JSON line instead of the table");
  CLI11_PARSE(app, argc, argv);
  try {
    if (*maps) return cmd_maps(rows, out, n, zoom);
    return cmd_vae(ckpt, corpus, out, n, size, zoom, json);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "insightmap-map-sheet: %s\n", e.what());
    return 1;
  }
}
