#include "io/exr_io.h"

#include <Imath/ImathBox.h>
#include <OpenEXR/Iex.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfCompression.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfIO.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfStringAttribute.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <system_error>

#include "io/atomic_file.h"
#include "io/image_header.h"

namespace umbra {
namespace {

constexpr const char* kAttributePrefix = "umbra.";
constexpr const char* kMaskChannel = "mask";

// An EXR file held in memory. OpenEXR requires read() to throw at the end of
// the data and to return false once the last byte has been read.
class MemoryIStream : public Imf::IStream {
 public:
  MemoryIStream(const char* data, std::size_t size, const std::string& name)
      : Imf::IStream(name.c_str()), data_(data), size_(size) {}

  bool isMemoryMapped() const override { return true; }

  bool read(char c[], int n) override {
    std::memcpy(c, Take(n), static_cast<std::size_t>(n));
    return pos_ < size_;
  }

  char* readMemoryMapped(int n) override { return const_cast<char*>(Take(n)); }

  uint64_t tellg() override { return pos_; }
  void seekg(uint64_t pos) override { pos_ = pos; }

 private:
  const char* Take(int n) {
    if (n < 0 || pos_ > size_ || static_cast<std::uint64_t>(n) > size_ - pos_)
      throw Iex::InputExc("unexpected end of file");
    const char* out = data_ + pos_;
    pos_ += static_cast<std::uint64_t>(n);
    return out;
  }

  const char* data_;
  std::uint64_t size_;
  std::uint64_t pos_ = 0;
};

// Collects the whole file in memory so that every byte is written (and every
// write error seen) by our own code rather than in OutputFile's destructor.
class MemoryOStream : public Imf::OStream {
 public:
  explicit MemoryOStream(const std::string& name) : Imf::OStream(name.c_str()) {}

  void write(const char c[], int n) override {
    if (n < 0) throw Iex::ArgExc("negative write size");
    const std::size_t end = pos_ + static_cast<std::size_t>(n);
    if (end > bytes_.size()) bytes_.resize(end);
    std::memcpy(bytes_.data() + pos_, c, static_cast<std::size_t>(n));
    pos_ = end;
  }
  uint64_t tellp() override { return pos_; }
  void seekp(uint64_t pos) override {
    pos_ = static_cast<std::size_t>(pos);
    if (pos_ > bytes_.size()) bytes_.resize(pos_);
  }

  const std::vector<char>& bytes() const { return bytes_; }

 private:
  std::vector<char> bytes_;
  std::size_t pos_ = 0;
};

void WriteBytesAtomically(const std::string& path, const std::vector<char>& bytes) {
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

// Picks the colour channels to read: R,G,B, else Y, else the only non-alpha,
// non-mask channel.
std::vector<std::string> ColourChannels(const Imf::ChannelList& channels) {
  if (channels.findChannel("R") && channels.findChannel("G") && channels.findChannel("B"))
    return {"R", "G", "B"};
  if (channels.findChannel("Y")) return {"Y"};
  std::vector<std::string> others;
  std::string all;
  for (Imf::ChannelList::ConstIterator it = channels.begin(); it != channels.end(); ++it) {
    const std::string name = it.name();
    all += (all.empty() ? "" : ",") + name;
    if (name != "A" && name != kMaskChannel) others.push_back(name);
  }
  if (others.size() == 1) return others;
  throw std::runtime_error("no R,G,B or Y channel and no single colour channel (channels: " +
                           (all.empty() ? std::string("none") : all) + ")");
}

EnvImage ReadFromInputFile(Imf::InputFile& file, std::map<std::string, std::string>* attributes) {
  const Imf::Header& header = file.header();
  const Imath::Box2i window = header.dataWindow();
  const long long width = static_cast<long long>(window.max.x) - window.min.x + 1;
  const long long height = static_cast<long long>(window.max.y) - window.min.y + 1;
  if (width <= 0 || height <= 0 || width * height > (1ll << 31))
    throw std::runtime_error("unsupported data window " + std::to_string(width) + "x" +
                             std::to_string(height));
  const std::vector<std::string> names = ColourChannels(header.channels());
  for (const std::string& name : names) {
    const Imf::Channel* channel = header.channels().findChannel(name);
    if (channel->xSampling != 1 || channel->ySampling != 1)
      throw std::runtime_error("channel " + name + " is subsampled, which is not supported");
  }
  const Imf::Channel* mask_channel = header.channels().findChannel(kMaskChannel);
  if (mask_channel && (mask_channel->xSampling != 1 || mask_channel->ySampling != 1)) mask_channel = nullptr;

  EnvImage image;
  image.width = static_cast<int>(width);
  image.height = static_cast<int>(height);
  image.channels = static_cast<int>(names.size());
  const std::size_t pixels = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  image.data.assign(pixels * names.size(), 0.0f);
  std::vector<float> mask;

  Imf::FrameBuffer frame_buffer;
  const std::size_t x_stride = sizeof(float) * names.size();
  for (std::size_t c = 0; c < names.size(); ++c)
    frame_buffer.insert(names[c], Imf::Slice::Make(Imf::FLOAT, image.data.data() + c, window, x_stride,
                                                   x_stride * static_cast<std::size_t>(width)));
  if (mask_channel) {
    mask.assign(pixels, 1.0f);
    frame_buffer.insert(kMaskChannel, Imf::Slice::Make(Imf::FLOAT, mask.data(), window, sizeof(float),
                                                       sizeof(float) * static_cast<std::size_t>(width)));
  }
  file.setFrameBuffer(frame_buffer);
  file.readPixels(window.min.y, window.max.y);

  if (mask_channel) {
    image.mask.resize(pixels);
    for (std::size_t i = 0; i < pixels; ++i) image.mask[i] = mask[i] > 0.5f ? 1 : 0;
  }
  if (attributes) {
    attributes->clear();
    const std::size_t prefix_length = std::strlen(kAttributePrefix);
    for (Imf::Header::ConstIterator it = header.begin(); it != header.end(); ++it) {
      const std::string name = it.name();
      if (name.compare(0, prefix_length, kAttributePrefix) != 0) continue;
      if (const auto* text = dynamic_cast<const Imf::StringAttribute*>(&it.attribute()))
        (*attributes)[name.substr(prefix_length)] = text->value();
    }
  }
  return image;
}

}  // namespace

EnvImage EnvImage::Zeros(int height, int width, int channels) {
  EnvImage image;
  image.height = height;
  image.width = width;
  image.channels = channels;
  image.data.assign(
      static_cast<std::size_t>(std::max(0, height)) * std::max(0, width) * std::max(0, channels), 0.0f);
  return image;
}

void WriteEnvExr(const std::string& path, const EnvImage& image,
                 const std::map<std::string, std::string>& attributes) {
  const std::string where = "cannot write EXR '" + path + "': ";
  if (image.width <= 0 || image.height <= 0)
    throw std::runtime_error(where + "empty image " + std::to_string(image.width) + "x" +
                             std::to_string(image.height));
  if (image.channels != 1 && image.channels != 3)
    throw std::runtime_error(where + std::to_string(image.channels) + " channels (1 or 3 supported)");
  const std::size_t pixels = static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height);
  if (image.data.size() != pixels * static_cast<std::size_t>(image.channels))
    throw std::runtime_error(where + "data has " + std::to_string(image.data.size()) + " values, expected " +
                             std::to_string(pixels * image.channels));
  if (!image.mask.empty() && image.mask.size() != pixels)
    throw std::runtime_error(where + "mask has " + std::to_string(image.mask.size()) + " entries, expected " +
                             std::to_string(pixels));

  std::vector<char> bytes;
  try {
    Imf::Header header(image.width, image.height);
    header.compression() = Imf::ZIP_COMPRESSION;
    const std::vector<std::string> names =
        image.channels == 1 ? std::vector<std::string>{"Y"} : std::vector<std::string>{"R", "G", "B"};
    for (const std::string& name : names) header.channels().insert(name, Imf::Channel(Imf::FLOAT));
    std::vector<float> mask;
    if (!image.mask.empty()) {
      header.channels().insert(kMaskChannel, Imf::Channel(Imf::FLOAT));
      mask.resize(pixels);
      for (std::size_t i = 0; i < pixels; ++i) mask[i] = image.mask[i] ? 1.0f : 0.0f;
    }
    for (const auto& [key, value] : attributes)
      header.insert(kAttributePrefix + key, Imf::StringAttribute(value));

    Imf::FrameBuffer frame_buffer;
    const std::size_t x_stride = sizeof(float) * names.size();
    // OpenEXR's Slice takes a non-const pointer for reading and writing alike; it only reads here.
    char* base = reinterpret_cast<char*>(const_cast<float*>(image.data.data()));
    for (std::size_t c = 0; c < names.size(); ++c)
      frame_buffer.insert(names[c], Imf::Slice(Imf::FLOAT, base + c * sizeof(float), x_stride,
                                               x_stride * static_cast<std::size_t>(image.width)));
    if (!mask.empty())
      frame_buffer.insert(kMaskChannel, Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(mask.data()),
                                                   sizeof(float), sizeof(float) * image.width));
    MemoryOStream stream(path);
    {
      Imf::OutputFile file(stream, header);
      file.setFrameBuffer(frame_buffer);
      file.writePixels(image.height);
    }
    bytes = stream.bytes();
  } catch (const std::exception& e) {
    throw std::runtime_error(where + e.what());
  }
  WriteBytesAtomically(path, bytes);
}

EnvImage ReadExr(const std::string& path, std::map<std::string, std::string>* attributes) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw std::runtime_error("cannot read EXR '" + path + "': no such file");
  CheckImageHeaderSize(path, "EXR image");  // before OpenEXR allocates the data window
  try {
    Imf::InputFile file(path.c_str());
    return ReadFromInputFile(file, attributes);
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot read EXR '" + path + "': " + e.what());
  }
}

EnvImage ReadExrFromMemory(const char* data, std::size_t size, const std::string& name_for_messages,
                           std::map<std::string, std::string>* attributes) {
  if (data == nullptr || size == 0) throw std::runtime_error("cannot read EXR '" + name_for_messages + "': no data");
  // The walk ReadExr's file gets: OpenEXR allocates an attribute's stated size and the data window before
  // reading them, and an asset package's payload is as untrusted as a file.
  CheckExrHeaderInMemory(data, size, name_for_messages, "EXR image");
  try {
    MemoryIStream stream(data, size, name_for_messages);
    Imf::InputFile file(stream);
    return ReadFromInputFile(file, attributes);
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot read EXR '" + name_for_messages + "': " + e.what());
  }
}

}  // namespace umbra
