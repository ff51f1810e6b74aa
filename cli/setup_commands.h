// `umbra calibrate` and `umbra align`: setting up a real camera
// (docs/SETUP.md). Thin commands over io/calibration.h: parse, run, report.
// Setup errors are exceptions (caught and printed by RunUmbra).
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace CLI {
class App;
}  // namespace CLI

namespace umbra {

struct CalibrateCliOptions {
  // --make-pattern OUT.png|OUT.pdf: write the printable pattern and stop.
  std::string make_pattern;
  std::string pattern = "9x6";  // inner corners, COLSxROWS
  std::string squares;          // or the number of squares, COLSxROWS (= inner corners + 1)
  double square_mm = 25;        // side of a square, millimetres (measure the print)
  double dpi = 300;             // --make-pattern PNG resolution
  double margin_mm = -1;        // --make-pattern white margin; < 0 = half a square

  std::vector<std::string> images;  // views of the pattern for the intrinsics
  std::string ground;               // the pattern lying on the ground
  std::vector<double> placement;    // x, y (m), yaw (deg)[, z (m)] of the pattern origin in the world
  int distortion = 5;               // coefficients to estimate: 0, 4, 5, 8
  std::string intrinsics_from;      // camera.yaml or scene file with known intrinsics
  double fx = 0, fy = 0, cx = -1, cy = -1;  // known intrinsics (all four, native pixels)
  std::vector<double> dist;         // known distortion with --fx...
  std::string output;               // camera.yaml
  std::string overlay;              // ground image overlay PNG; "" = OUTPUT_STEM_ground.png
  std::string scene, scene_out;     // optional: a copy of SCENE with the new camera block
};

struct AlignCliOptions {
  std::string scene, frame, object, output, overlay;
  bool fit_scale = false;
  double search_cm = 4;    // coarse search half-width in X and Y
  double search_deg = 15;  // coarse search half-width in rotation
};

int RunCalibrate(const CalibrateCliOptions& options);
int RunAlign(const AlignCliOptions& options);

// Register the subcommands on `app`; when one is chosen, its callback sets
// `run` (which must outlive the parse) to the command.
void AddCalibrateCommand(CLI::App& app, std::function<int()>& run);
void AddAlignCommand(CLI::App& app, std::function<int()>& run);
// Both: calibrate, then align.
void AddSetupCommands(CLI::App& app, std::function<int()>& run);

}  // namespace umbra
