# A project outside cvsid that uses its installed package (ctest install_consumer builds it).
cmake_minimum_required(VERSION 3.25)
# CONSUMER_LANGUAGES: "C,CXX" or "CXX" (a C++-only project must find the package as well).
set(CONSUMER_LANGUAGES "C,CXX" CACHE STRING "languages of the consumer project, comma-separated")
string(REPLACE "," ";" consumer_languages "${CONSUMER_LANGUAGES}")
project(cvsid_consumer LANGUAGES ${consumer_languages})
find_package(cvsid 0.1 CONFIG REQUIRED)
add_executable(consumer main.cpp)
# cvsid::fit_job pulls in every other exported library (fitting, results, data, core) and their
# Debian dependencies: the package must resolve them all.
target_link_libraries(consumer PRIVATE cvsid::core cvsid::fit_job)
