// Sample decoding of the WFDB signal-file formats (signal(5) of the WFDB Software Package), the
// one table of formats the header parser and the reader share. Internal to data/ (wfdb.cpp).
//
//   format  layout (per sample, file order)                      invalid code  ADC bits
//   8       8-bit two's complement first difference               none          8
//           (value = previous value of the signal + difference,
//           starting from the header's initial value)
//   16      16-bit two's complement, little endian                -32768        16
//   24      24-bit two's complement, little endian                -2^23         24
//   32      32-bit two's complement, little endian                -2^31         32
//   61      16-bit two's complement, big endian                   -32768        16
//   80      8-bit offset binary (byte - 128)                      -128          8
//   160     16-bit offset binary, little endian (word - 32768)    -32768        16
//   212     two 12-bit samples in 3 bytes: s0 = b0 | (b1 & 0x0F) << 8,
//           s1 = b2 | (b1 & 0xF0) << 4                            -2048         12
//   310     three 10-bit samples in two little-endian 16-bit words w0, w1:
//           s0 = w0 bits 1-10, s1 = w1 bits 1-10,
//           s2 = w0 bits 11-15 (low) + w1 bits 11-15 (high)       -512          10
//   311     three 10-bit samples in a little-endian 32-bit word:
//           bits 0-9, 10-19, 20-29                                -512          10
//   508/516/524  FLAC stream, one FLAC channel per signal of the file, at most 8/16/24 bits
//                (libFLAC); "+offset" = samples per channel to skip -128/-32768/-2^23
// A trailing partial group (212: one sample in 2 bytes; 310: one sample in 2 bytes; 311: one
// sample in 2, two in 3 bytes) holds the samples it has room for.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace cvsid::data::wfdb_detail {

struct FormatInfo {
  int format = 0;
  int adc_bits = 0;                    // default ADC resolution
  std::optional<std::int32_t> invalid;  // the "invalid sample" code, none for format 8
  bool flac = false;
  bool differences = false;            // format 8
};

// nullptr if `format` is not a signal format (0, the null signal, is not in the table).
const FormatInfo* format_info(int format);
// "8, 16, 24, 32, 61, 80, 160, 212, 310, 311, 508, 516, 524"
std::string supported_formats();

// Whole samples held by `payload_bytes` bytes of a byte-oriented (non-FLAC) format.
std::int64_t samples_in(int format, std::int64_t payload_bytes);

// Decodes the first n samples of a byte-oriented format from `bytes` (the caller checked with
// samples_in that they are there). Format 8 yields the raw differences.
void decode_samples(std::string_view bytes, int format, std::int64_t n, std::int32_t* out);

struct FlacSamples {
  std::vector<std::int32_t> file_order;  // frames x (channels x spf): signal k's spf samples in turn
  std::int64_t frames = 0;               // whole frames decoded
  std::string error;                     // non-empty: why the stream is unusable
};

// Decodes a FLAC signal file of `channels` signals with `spf` samples per frame each (WFDB
// requires the same spf for every signal of a FLAC file), at most max_frames frames, after
// dropping the first skip_samples samples of every channel (the header's "+offset", which for
// FLAC counts samples, not bytes).
FlacSamples decode_flac(std::string_view bytes, int format, int channels, int spf, std::int64_t max_frames,
                        std::int64_t skip_samples = 0);

}  // namespace cvsid::data::wfdb_detail
