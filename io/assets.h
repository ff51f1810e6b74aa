// Conversion of third-party assets into the project's own formats, run at
// set-up time (scripts/setup.sh via the umbra CLI), never at run time.
//
// HDRIs come from the npm package @pmndrs/assets (hdri/NAME.exr.js, each
// `export default 'data:application/exr;base64,...'`: a half-float, DWAB
// compressed equirect EXR from Poly Haven, CC0). Decoded, they hold negative
// values (lossy-compression ringing); conversion clamps them to 0 and says so.
#pragma once

#include <string>
#include <vector>

namespace umbra {

struct HdriConversion {
  std::string name;            // "park" for park.exr.js
  std::string output;          // path of the written (or up-to-date) EXR
  int width = 0;               // pixels
  int height = 0;              // pixels
  long negatives_clamped = 0;  // channel values < 0 (and non-finite ones) set to 0
  float min_value = 0.0f;      // smallest finite value in the source, before clamping
  bool skipped = false;        // true: the output was newer than the input and was kept
};

// Decodes the base64 data URL in `exr_js_path`, clamps negative (and
// non-finite) values to 0 and writes a float32 RGB ZIP EXR to `out_exr`
// (atomically) with attributes umbra.source (the .js file name),
// umbra.negatives_clamped, umbra.min_value and umbra.kind = "hdri". Throws
// std::runtime_error naming the file if it has no data URL, holds a
// character outside the base64 alphabet, or the EXR does not decode.
HdriConversion ConvertHdriJs(const std::string& exr_js_path, const std::string& out_exr);

// Converts every *.exr.js in `hdri_js_dir` to out_dir/NAME.exr (out_dir is
// created), in name order; a conversion whose output is newer than its input
// (and readable) is skipped and reported with skipped = true.
std::vector<HdriConversion> ConvertAllHdris(const std::string& hdri_js_dir, const std::string& out_dir);

// Standard base64 (RFC 4648, '=' padding optional, no whitespace inside).
// Throws std::runtime_error naming `name_for_messages` and the offset of the
// first invalid character.
std::vector<char> DecodeBase64(const std::string& text, const std::string& name_for_messages);

}  // namespace umbra
