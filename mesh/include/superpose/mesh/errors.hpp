// The small exception hierarchy of superpose. Library code throws; apps/ maps to exit codes.
#pragma once
#include <stdexcept>
#include <string>

namespace superpose {

// Base of every error superpose throws on purpose.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The caller's data is wrong: a session field, a marker set, a mesh that breaks a precondition.
class InvalidInputError : public Error {
 public:
  using Error::Error;
};

// A file could not be read or written, or its content does not parse.
class IoError : public Error {
 public:
  using Error::Error;
};

// A numerical stage could not produce a result (singular system, no correspondences at all).
class SolverError : public Error {
 public:
  using Error::Error;
};

// The run was interrupted (SIGINT/SIGTERM) between two units of work.
class InterruptedError : public Error {
 public:
  using Error::Error;
};

}  // namespace superpose
