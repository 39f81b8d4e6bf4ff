// Names of the cvsid results schema (docs/schema.md documents every dataset, shape and unit).
//
// Writers use these constants instead of string literals so a renamed group is a compile error,
// not a silently different file. Dataset names below the groups are documented in docs/schema.md;
// they are spelled at the writer because each is written in one place.
#pragma once
#include <cstdint>
#include <string_view>

namespace cvsid::results::schema {

inline constexpr std::string_view kName = "cvsid-results";  // root attribute "schema"
inline constexpr std::int64_t kVersion = 1;                 // root attribute "schema_version"

// Root attributes (all scalar; schema_version int64, the others variable-length UTF-8 strings).
inline constexpr std::string_view kAttrSchema = "schema";
inline constexpr std::string_view kAttrSchemaVersion = "schema_version";
inline constexpr std::string_view kAttrEngineVersion = "engine_version";
inline constexpr std::string_view kAttrCreatedUtc = "created_utc";
inline constexpr std::string_view kAttrCommandLine = "command_line";
inline constexpr std::string_view kAttrConfig = "config";

// Top-level groups, one per kind of run (a file may hold several).
inline constexpr std::string_view kSimulation = "/simulation";  // cvsid simulate / baroreflex
inline constexpr std::string_view kBatch = "/batch";            // many simulated instances
inline constexpr std::string_view kFit = "/fit";                // cvsid fit
inline constexpr std::string_view kStudy = "/study";            // cvsid study
inline constexpr std::string_view kTune = "/tune";              // cvsid tune
inline constexpr std::string_view kPopulation = "/population";  // cvsid fit --population
inline constexpr std::string_view kRecord = "/record";          // cvsid import wfdb --signals

}  // namespace cvsid::results::schema
