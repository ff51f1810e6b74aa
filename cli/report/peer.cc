// The peer gets the same single thread as our timings (the *_NUM_THREADS
// variables) so the speed ratios compare like with like.
#include "cli/report/peer.h"

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <spdlog/fmt/fmt.h>

#include "estimator/regularizer.h"

namespace umbra::report {

namespace fs = std::filesystem;

void ExportForPeer(const Report& r) {
  const Model& model = r.main->model;
  const fs::path dir = fs::path(r.out_dir) / "peer";
  fs::create_directories(dir);
  const Eigen::MatrixXf& A = model.transport.A[0];
  const Eigen::MatrixXd& B = model.systems[0].B;
  WriteRaw((dir / "A.f32").string(), A.data(), static_cast<std::size_t>(A.size()));
  WriteRaw((dir / "B.f64").string(), B.data(), static_cast<std::size_t>(B.size()));
  WriteRaw((dir / "dy.f32").string(), r.set.dy.data(), static_cast<std::size_t>(r.set.dy.size()));
  WriteRaw((dir / "dx_exact.f64").string(), r.dx_exact.data(), static_cast<std::size_t>(r.dx_exact.size()));
  const SolverRun* def = FindRun(r, "cholesky");
  const SolverRun* dense = FindRun(r, "dense");
  const Eigen::MatrixXd& dx_default = def ? def->dx : r.dx_exact;
  const Eigen::MatrixXd& dx_dense = dense ? dense->dx : r.dx_exact;
  WriteRaw((dir / "dx_default.f64").string(), dx_default.data(), static_cast<std::size_t>(dx_default.size()));
  WriteRaw((dir / "dx_dense.f64").string(), dx_dense.data(), static_cast<std::size_t>(dx_dense.size()));
  // D's rows as (i, j) pairs, read back from D^T D (each neighbour pair adds -1 off the diagonal).
  const Eigen::MatrixXd dtd = SmoothnessGram(model.transport.grid, model.transport.kept_texels);
  std::vector<std::int32_t> edges;
  for (Eigen::Index j = 0; j < dtd.cols(); ++j)
    for (Eigen::Index i = 0; i < j; ++i)
      for (int c = 0; c < static_cast<int>(std::lround(-dtd(i, j))); ++c) {
        edges.push_back(static_cast<std::int32_t>(i));
        edges.push_back(static_cast<std::int32_t>(j));
      }
  WriteRaw((dir / "edges.i32").string(), edges.data(), edges.size());
  const long m = A.rows(), n = A.cols(), f = r.set.dy.cols();
  std::string manifest = fmt::format(
      "{{\n  \"M\": {}, \"N\": {}, \"F\": {}, \"E\": {},\n  \"scale\": {:.17g}, \"lambda_s\": {:.17g}, "
      "\"lambda_r\": {:.17g},\n  \"lstsq_frames\": {}, \"repeats\": {},\n  \"arrays\": {{\n"
      "    \"A\": {{\"file\": \"A.f32\", \"dtype\": \"float32\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"B\": {{\"file\": \"B.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"dy\": {{\"file\": \"dy.f32\", \"dtype\": \"float32\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"dx_exact\": {{\"file\": \"dx_exact.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"dx_default\": {{\"file\": \"dx_default.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": "
      "\"F\"}},\n"
      "    \"dx_dense\": {{\"file\": \"dx_dense.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"edges\": {{\"file\": \"edges.i32\", \"dtype\": \"int32\", \"shape\": [{}, 2], \"order\": \"C\"}},\n"
      "    \"y_abs\": {{\"file\": \"y_abs.f32\", \"dtype\": \"float32\", \"shape\": [{}], \"order\": \"F\"}},\n"
      "    \"x_admm\": {{\"file\": \"x_admm.f64\", \"dtype\": \"float64\", \"shape\": [{}], \"order\": \"F\"}}\n"
      "  }}\n}}\n",
      m, n, f, edges.size() / 2, model.systems[0].scale, model.regularization.lambda_s, model.regularization.lambda_r,
      r.spec.peer_lstsq_frames, r.spec.peer_repeats, m, n, n, n, m, f, n, f, n, f, n, f, edges.size() / 2, m, n);
  WriteText((dir / "manifest.json").string(), manifest);
}

void RunPeer(Report* r, bool skip) {
  if (r->spec.peer_script.empty()) {
    r->peer_note = "the spec has no `peer` entry: the NumPy/SciPy peer was not run";
    return;
  }
  if (skip) {
    r->peer_note = "--skip-peer: the NumPy/SciPy peer was not run";
    return;
  }
  if (!fs::exists(r->spec.python)) {
    r->peer_note = fmt::format("{} is missing: the NumPy/SciPy peer was not run (install python3-numpy and "
                               "python3-scipy; the matrices are exported in peer/)",
                               r->spec.python);
    return;
  }
  const fs::path dir = fs::path(r->out_dir) / "peer";
  const fs::path json = dir / "peer.json", log = dir / "peer.log";
  fs::remove(json);
  // Single-threaded BLAS, like our timings.
  const std::string command = fmt::format(
      "OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 '{}' '{}' '{}' --out '{}' > '{}' 2>&1",
      r->spec.python, r->spec.peer_script, dir.string(), json.string(), log.string());
  Log()->info("running the peer: {}", command);
  const int rc = std::system(command.c_str());
  if (rc != 0 || !fs::exists(json)) {
    std::ifstream in(log);
    std::stringstream text;
    text << in.rdbuf();
    std::string tail = text.str();
    if (tail.size() > 600) tail = tail.substr(tail.size() - 600);
    r->peer_note = fmt::format("the peer failed (exit {}); the end of {}:\n\n```\n{}\n```", rc, log.string(), tail);
    Log()->warn("{}", r->peer_note);
    return;
  }
  r->peer = YAML::LoadFile(json.string());
  r->peer_ran = true;
}

double PeerNumber(const Report& r, const std::string& key) {
  if (!r.peer_ran || !r.peer[key] || r.peer[key].IsNull()) return NAN;
  try {
    return r.peer[key].as<double>();
  } catch (const YAML::Exception&) {
    return NAN;
  }
}

// What the peer's BLAS is, from the library paths it loaded.
std::string PeerBlas(const Report& r) {
  if (!r.peer_ran || !r.peer["blas"]) return "unknown";
  const std::string b = r.peer["blas"].as<std::string>();
  if (b.find("openblas") != std::string::npos) return "OpenBLAS";
  if (b.find("mkl") != std::string::npos) return "MKL";
  if (b.find("blis") != std::string::npos) return "BLIS";
  if (b.find("/blas/libblas") != std::string::npos) return "netlib reference BLAS";
  return "unknown BLAS";
}

}  // namespace umbra::report
