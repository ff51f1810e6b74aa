// Image dimensions read from a file's header, before any decoding: a small
// file that decodes to gigabytes (a 1 MB PNG of 30000 x 30000) is refused at
// the cost of reading a few hundred bytes. Knows PNG (IHDR), JPEG (SOFn),
// PNM (P1-P6), BMP, TIFF (ImageWidth, ImageLength of the first IFD) and
// OpenEXR (dataWindow); other formats are left to the decoder's own limits.
// Thread-safe (no state).
#pragma once

#include <cstddef>
#include <optional>
#include <string>

namespace umbra {

struct ImageHeaderSize {
  long long width = 0;   // pixels
  long long height = 0;  // pixels
};

// The size the header states, or nullopt if the format is not one of the
// above or the header is unreadable (the decoder then reports the problem).
std::optional<ImageHeaderSize> ReadImageHeaderSize(const std::string& path);

// Throws std::runtime_error "'PATH': image is W x H px, beyond the M x M px
// allowed (what)" if the header states more than `max_side` pixels on either
// side (default limits::kMaxImageSidePx). Call before cv::imread / ReadExr.
// For OpenEXR it also throws if a header attribute states more bytes than the
// rest of the file holds (OpenEXR would allocate that size before reading);
// for TIFF if the header is cut short, the first IFD lies outside the file,
// states an entry count libtiff refuses or lacks a SHORT or LONG ImageWidth
// or ImageLength, and for BigTIFF; and for any file that is not PNG, JPEG,
// PNM (P1-P6), BMP, TIFF or OpenEXR by its magic (OpenCV would pick another
// decoder from the content).
void CheckImageHeaderSize(const std::string& path, const std::string& what, long long max_side = 0);

// The same checks for an OpenEXR file held in memory (ReadExrFromMemory):
// the header walk over `data`, errors naming `name_for_messages`. Bytes
// without the EXR magic are left to OpenEXR, which refuses them unread.
void CheckExrHeaderInMemory(const char* data, std::size_t size, const std::string& name_for_messages,
                            const std::string& what, long long max_side = 0);

}  // namespace umbra
