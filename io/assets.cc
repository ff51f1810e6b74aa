#include "io/assets.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include "io/exr_io.h"
#include "io/image_io.h"

namespace umbra {
namespace {

constexpr const char* kExrJsSuffix = ".exr.js";

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read '" + path + "'");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw std::runtime_error("read error on '" + path + "'");
  return text.str();
}

bool EndsWith(const std::string& text, const std::string& suffix) {
  return text.size() >= suffix.size() &&
         text.compare(text.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string HdriName(const std::string& path) {
  std::string file = std::filesystem::path(path).filename().string();
  if (EndsWith(file, kExrJsSuffix)) file.resize(file.size() - std::char_traits<char>::length(kExrJsSuffix));
  return file;
}

int Base64Value(char c) {
  if (c >= 'A' && c <= 'Z') return c - 'A';
  if (c >= 'a' && c <= 'z') return c - 'a' + 26;
  if (c >= '0' && c <= '9') return c - '0' + 52;
  if (c == '+') return 62;
  if (c == '/') return 63;
  return -1;
}

// The payload of `export default 'data:application/exr;base64,PAYLOAD'`.
std::string ExtractPayload(const std::string& text, const std::string& path) {
  static const std::string kMarker = "data:application/exr;base64,";
  const std::size_t marker = text.find(kMarker);
  if (marker == std::string::npos)
    throw std::runtime_error("'" + path + "' holds no 'data:application/exr;base64,' URL");
  if (marker == 0 || (text[marker - 1] != '\'' && text[marker - 1] != '"' && text[marker - 1] != '`'))
    throw std::runtime_error("'" + path + "': the data URL is not a quoted string");
  const char quote = text[marker - 1];
  const std::size_t begin = marker + kMarker.size();
  const std::size_t end = text.find(quote, begin);
  if (end == std::string::npos) throw std::runtime_error("'" + path + "': the data URL string is not closed");
  return text.substr(begin, end - begin);
}

}  // namespace

std::vector<char> DecodeBase64(const std::string& text, const std::string& name_for_messages) {
  std::size_t length = text.size();
  std::size_t padding = 0;
  while (length > 0 && text[length - 1] == '=' && padding < 2) {
    --length;
    ++padding;
  }
  std::vector<char> out;
  out.reserve(length / 4 * 3 + 2);
  std::uint32_t accumulator = 0;
  int bits = 0;
  for (std::size_t i = 0; i < length; ++i) {
    const int value = Base64Value(text[i]);
    if (value < 0) {
      const unsigned char c = static_cast<unsigned char>(text[i]);
      std::ostringstream message;
      message << "'" << name_for_messages << "': invalid base64 character ";
      if (c >= 0x20 && c < 0x7f)
        message << "'" << text[i] << "'";
      else
        message << "0x" << std::hex << static_cast<int>(c) << std::dec;
      message << " at offset " << i << " of the payload";
      throw std::runtime_error(message.str());
    }
    accumulator = (accumulator << 6) | static_cast<std::uint32_t>(value);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(static_cast<char>((accumulator >> bits) & 0xff));
    }
  }
  // Checked after the characters so that a stray character is reported as such.
  if (length % 4 == 1 || (padding > 0 && (length + padding) % 4 != 0))
    throw std::runtime_error("'" + name_for_messages + "': base64 payload has an invalid length (" +
                             std::to_string(text.size()) + " characters)");
  return out;
}

HdriConversion ConvertHdriJs(const std::string& exr_js_path, const std::string& out_exr) {
  const std::string text = ReadText(exr_js_path);
  const std::vector<char> bytes = DecodeBase64(ExtractPayload(text, exr_js_path), exr_js_path);
  EnvImage image = ReadExrFromMemory(bytes.data(), bytes.size(), exr_js_path);

  HdriConversion result;
  result.name = HdriName(exr_js_path);
  result.output = out_exr;
  result.width = image.width;
  result.height = image.height;
  bool any_finite = false;
  for (float& value : image.data) {
    if (!std::isfinite(value)) {
      value = 0.0f;
      ++result.negatives_clamped;
      continue;
    }
    if (!any_finite || value < result.min_value) result.min_value = value;
    any_finite = true;
    if (value < 0.0f) {
      value = 0.0f;
      ++result.negatives_clamped;
    }
  }
  if (image.channels == 1) {
    EnvImage rgb = EnvImage::Zeros(image.height, image.width, 3);
    for (std::size_t p = 0; p < image.data.size(); ++p)
      for (int c = 0; c < 3; ++c) rgb.data[p * 3 + c] = image.data[p];
    image = std::move(rgb);
  }
  image.mask.clear();
  std::ostringstream min_text;
  min_text << result.min_value;
  WriteEnvExr(out_exr, image,
              {{"kind", "hdri"},
               {"source", std::filesystem::path(exr_js_path).filename().string()},
               {"negatives_clamped", std::to_string(result.negatives_clamped)},
               {"min_value", min_text.str()}});
  IoLogger()->info(
      "{}: {}x{} HDRI written to {}; clamped {} negative or non-finite values to 0 (source minimum {})",
      result.name, result.width, result.height, out_exr, result.negatives_clamped, result.min_value);
  return result;
}

std::vector<HdriConversion> ConvertAllHdris(const std::string& hdri_js_dir, const std::string& out_dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(hdri_js_dir, ec))
    throw std::runtime_error("'" + hdri_js_dir + "' is not a directory");
  fs::create_directories(out_dir, ec);
  if (ec) throw std::runtime_error("cannot create '" + out_dir + "': " + ec.message());
  std::vector<fs::path> inputs;
  for (const fs::directory_entry& entry : fs::directory_iterator(hdri_js_dir))
    if (entry.is_regular_file() && EndsWith(entry.path().filename().string(), kExrJsSuffix))
      inputs.push_back(entry.path());
  std::sort(inputs.begin(), inputs.end());

  std::vector<HdriConversion> results;
  for (const fs::path& input : inputs) {
    const std::string name = HdriName(input.string());
    const fs::path output = fs::path(out_dir) / (name + ".exr");
    std::error_code time_error;
    const auto output_time = fs::last_write_time(output, time_error);
    if (!time_error && output_time > fs::last_write_time(input)) {
      try {
        std::map<std::string, std::string> attributes;
        const EnvImage existing = ReadExr(output.string(), &attributes);
        HdriConversion kept;
        kept.name = name;
        kept.output = output.string();
        kept.width = existing.width;
        kept.height = existing.height;
        kept.skipped = true;
        if (auto it = attributes.find("negatives_clamped"); it != attributes.end())
          kept.negatives_clamped = std::stol(it->second);
        if (auto it = attributes.find("min_value"); it != attributes.end())
          kept.min_value = std::stof(it->second);
        IoLogger()->debug("{}: {} is up to date", name, output.string());
        results.push_back(kept);
        continue;
      } catch (const std::exception& e) {
        IoLogger()->warn("{}: existing {} is unreadable ({}), converting again", name, output.string(),
                         e.what());
      }
    }
    results.push_back(ConvertHdriJs(input.string(), output.string()));
  }
  return results;
}

}  // namespace umbra
