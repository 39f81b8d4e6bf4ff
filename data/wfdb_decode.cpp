#include "data/wfdb_decode.hpp"

#include <FLAC/stream_decoder.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <memory>

namespace cvsid::data::wfdb_detail {

namespace {

constexpr std::int32_t kMin24 = -(1 << 23);
constexpr std::int32_t kMin32 = INT32_MIN;

constexpr std::array<FormatInfo, 13> kFormats{{
    {8, 8, std::nullopt, false, true},
    {16, 16, -32768, false, false},
    {24, 24, kMin24, false, false},
    {32, 32, kMin32, false, false},
    {61, 16, -32768, false, false},
    {80, 8, -128, false, false},
    {160, 16, -32768, false, false},
    {212, 12, -2048, false, false},
    {310, 10, -512, false, false},
    {311, 10, -512, false, false},
    {508, 8, -128, true, false},
    {516, 16, -32768, true, false},
    {524, 24, kMin24, true, false},
}};

std::int32_t sext(std::uint32_t x, int bits) {
  const std::uint32_t sign = 1u << (bits - 1);
  return static_cast<std::int32_t>((x ^ sign)) - static_cast<std::int32_t>(sign);
}

struct DecoderDeleter {
  void operator()(FLAC__StreamDecoder* d) const { FLAC__stream_decoder_delete(d); }
};

struct FlacState {
  std::string_view bytes;
  std::size_t pos = 0;
  int channels = 0, spf = 1, max_bits = 0;
  std::int64_t max_samples = 0;  // per channel
  std::int64_t samples = 0;      // per channel, decoded so far
  std::int64_t skip = 0;         // per channel, still to drop at the start
  FlacSamples* out = nullptr;
  std::string error;
};

FLAC__StreamDecoderReadStatus read_cb(const FLAC__StreamDecoder*, FLAC__byte buffer[], size_t* n, void* client) {
  auto& s = *static_cast<FlacState*>(client);
  if (s.pos >= s.bytes.size()) {
    *n = 0;
    return FLAC__STREAM_DECODER_READ_STATUS_END_OF_STREAM;
  }
  *n = std::min(*n, s.bytes.size() - s.pos);
  std::memcpy(buffer, s.bytes.data() + s.pos, *n);
  s.pos += *n;
  return FLAC__STREAM_DECODER_READ_STATUS_CONTINUE;
}

FLAC__StreamDecoderWriteStatus write_cb(const FLAC__StreamDecoder*, const FLAC__Frame* frame,
                                        const FLAC__int32* const buffer[], void* client) {
  auto& s = *static_cast<FlacState*>(client);
  if (!s.error.empty()) return FLAC__STREAM_DECODER_WRITE_STATUS_ABORT;  // STREAMINFO already refused
  if (static_cast<int>(frame->header.channels) != s.channels) {
    s.error = "FLAC frame has " + std::to_string(frame->header.channels) + " channels, the header has " +
              std::to_string(s.channels) + " signals in this file";
    return FLAC__STREAM_DECODER_WRITE_STATUS_ABORT;
  }
  if (static_cast<int>(frame->header.bits_per_sample) > s.max_bits) {
    s.error = "FLAC frame has " + std::to_string(frame->header.bits_per_sample) + "-bit samples, format allows " +
              std::to_string(s.max_bits);
    return FLAC__STREAM_DECODER_WRITE_STATUS_ABORT;
  }
  const auto block = static_cast<std::int64_t>(frame->header.blocksize);
  // The header's "+offset" of a FLAC file counts samples per channel to skip (not bytes).
  const std::int64_t skip = std::min(block, s.skip);
  s.skip -= skip;
  const std::int64_t n = block - skip;
  const std::int64_t take = std::min(n, s.max_samples - s.samples);
  const std::int64_t stride = static_cast<std::int64_t>(s.channels) * s.spf;
  auto& v = s.out->file_order;
  const std::int64_t total = s.samples + take;
  v.resize(static_cast<std::size_t>(((total + s.spf - 1) / s.spf) * stride));
  for (int c = 0; c < s.channels; ++c) {
    const FLAC__int32* src = buffer[c] + skip;
    for (std::int64_t i = 0; i < take; ++i) {
      const std::int64_t k = s.samples + i;
      v[static_cast<std::size_t>((k / s.spf) * stride + c * s.spf + k % s.spf)] = src[i];
    }
  }
  s.samples = total;
  if (take < n) return FLAC__STREAM_DECODER_WRITE_STATUS_ABORT;  // enough: the rest is not read
  return FLAC__STREAM_DECODER_WRITE_STATUS_CONTINUE;
}

void metadata_cb(const FLAC__StreamDecoder*, const FLAC__StreamMetadata* m, void* client) {
  auto& s = *static_cast<FlacState*>(client);
  if (m->type != FLAC__METADATA_TYPE_STREAMINFO || !s.error.empty()) return;
  const auto& si = m->data.stream_info;
  if (static_cast<int>(si.channels) != s.channels) {
    s.error = "FLAC stream has " + std::to_string(si.channels) + " channels, the header has " +
              std::to_string(s.channels) + " signals in this file";
  } else if (static_cast<int>(si.bits_per_sample) > s.max_bits) {
    s.error = "FLAC stream has " + std::to_string(si.bits_per_sample) + "-bit samples, format allows at most " +
              std::to_string(s.max_bits);
  }
}

void error_cb(const FLAC__StreamDecoder*, FLAC__StreamDecoderErrorStatus status, void* client) {
  auto& s = *static_cast<FlacState*>(client);
  if (s.error.empty()) s.error = std::string("FLAC decoding error: ") + FLAC__StreamDecoderErrorStatusString[status];
}

}  // namespace

const FormatInfo* format_info(int format) {
  for (const auto& f : kFormats) {
    if (f.format == format) return &f;
  }
  return nullptr;
}

std::string supported_formats() {
  std::string s;
  for (const auto& f : kFormats) s += (s.empty() ? "" : ", ") + std::to_string(f.format);
  return s;
}

std::int64_t samples_in(int format, std::int64_t b) {
  switch (format) {
    case 8:
    case 80: return b;
    case 16:
    case 61:
    case 160: return b / 2;
    case 24: return b / 3;
    case 32: return b / 4;
    case 212: return (b / 3) * 2 + (b % 3 >= 2 ? 1 : 0);
    case 310: return (b / 4) * 3 + (b % 4 >= 2 ? 1 : 0);
    case 311: return (b / 4) * 3 + (b % 4 >= 2 ? 1 : 0) + (b % 4 >= 3 ? 1 : 0);
    default: return 0;
  }
}

void decode_samples(std::string_view bytes, int format, std::int64_t n, std::int32_t* v) {
  if (n <= 0) return;
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  auto u16 = [b](std::int64_t p) { return static_cast<std::uint32_t>(b[p] | (b[p + 1] << 8)); };
  switch (format) {
    case 8:
      for (std::int64_t i = 0; i < n; ++i) v[i] = static_cast<std::int8_t>(b[i]);
      return;
    case 80:
      for (std::int64_t i = 0; i < n; ++i) v[i] = static_cast<std::int32_t>(b[i]) - 128;
      return;
    case 16:
      for (std::int64_t i = 0; i < n; ++i) v[i] = static_cast<std::int16_t>(u16(2 * i));
      return;
    case 61:
      for (std::int64_t i = 0; i < n; ++i) v[i] = static_cast<std::int16_t>((b[2 * i] << 8) | b[2 * i + 1]);
      return;
    case 160:
      for (std::int64_t i = 0; i < n; ++i) v[i] = static_cast<std::int32_t>(u16(2 * i)) - 32768;
      return;
    case 24:
      for (std::int64_t i = 0; i < n; ++i) {
        v[i] = sext(b[3 * i] | (b[3 * i + 1] << 8) | (static_cast<std::uint32_t>(b[3 * i + 2]) << 16), 24);
      }
      return;
    case 32:
      for (std::int64_t i = 0; i < n; ++i) {
        const std::int64_t p = 4 * i;
        v[i] = static_cast<std::int32_t>(u16(p) | (u16(p + 2) << 16));
      }
      return;
    case 212:
      for (std::int64_t i = 0; i < n; ++i) {
        const std::int64_t p = (i / 2) * 3;
        v[i] = sext(i % 2 == 0 ? (b[p] | ((b[p + 1] & 0x0Fu) << 8)) : (b[p + 2] | ((b[p + 1] & 0xF0u) << 4)), 12);
      }
      return;
    case 310:
      for (std::int64_t i = 0; i < n; ++i) {
        const std::int64_t p = (i / 3) * 4;
        switch (i % 3) {
          case 0: v[i] = sext((u16(p) >> 1) & 0x3FF, 10); break;
          case 1: v[i] = sext((u16(p + 2) >> 1) & 0x3FF, 10); break;
          default: v[i] = sext((u16(p) >> 11) | ((u16(p + 2) >> 11) << 5), 10); break;
        }
      }
      return;
    case 311:
      for (std::int64_t i = 0; i < n; ++i) {
        const std::int64_t p = (i / 3) * 4;
        switch (i % 3) {
          case 0: v[i] = sext(u16(p) & 0x3FF, 10); break;
          case 1: v[i] = sext((u16(p + 1) >> 2) & 0x3FF, 10); break;
          default: v[i] = sext((u16(p + 2) >> 4) & 0x3FF, 10); break;
        }
      }
      return;
    default:
      return;
  }
}

FlacSamples decode_flac(std::string_view bytes, int format, int channels, int spf, std::int64_t max_frames,
                        std::int64_t skip_samples) {
  FlacSamples out;
  if (bytes.size() < 4 || bytes.substr(0, 4) != "fLaC") {
    out.error = "not a FLAC stream (no 'fLaC' signature)";
    return out;
  }
  std::unique_ptr<FLAC__StreamDecoder, DecoderDeleter> dec(FLAC__stream_decoder_new());
  if (!dec) {
    out.error = "cannot create a FLAC decoder (out of memory)";
    return out;
  }
  FlacState s;
  s.bytes = bytes;
  s.channels = channels;
  s.spf = spf;
  s.max_bits = format_info(format)->adc_bits;
  s.max_samples = max_frames * spf;
  s.skip = skip_samples;
  s.out = &out;
  if (FLAC__stream_decoder_init_stream(dec.get(), read_cb, nullptr, nullptr, nullptr, nullptr, write_cb,
                                       metadata_cb, error_cb, &s) != FLAC__STREAM_DECODER_INIT_STATUS_OK) {
    out.error = "cannot initialise the FLAC decoder";
    return out;
  }
  FLAC__stream_decoder_process_until_end_of_stream(dec.get());
  const bool aborted = FLAC__stream_decoder_get_state(dec.get()) == FLAC__STREAM_DECODER_ABORTED;
  FLAC__stream_decoder_finish(dec.get());
  if (!s.error.empty()) {
    out.error = s.error;
  } else if (aborted && s.samples < s.max_samples) {
    out.error = "FLAC decoding aborted";
  }
  out.frames = s.samples / spf;
  out.file_order.resize(static_cast<std::size_t>(out.frames * channels * spf));
  return out;
}

}  // namespace cvsid::data::wfdb_detail
