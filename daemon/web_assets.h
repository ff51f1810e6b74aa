// The web view's static files (daemon/web_assets/), built into the binary
// by cmake/embed_assets.cmake: no CDN, no files to install. Immutable.
#pragma once

#include <cstddef>
#include <vector>

namespace umbra {

struct WebAsset {
  const char* path;          // "/assets/index.html", "/assets/app.js", ...
  const char* content_type;  // "text/html; charset=utf-8", ...
  const unsigned char* data;
  std::size_t size;  // bytes
};

// Every asset, in file-name order.
const std::vector<WebAsset>& WebAssets();

}  // namespace umbra
