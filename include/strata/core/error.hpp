#pragma once
/// @file
/// Errors: every bad input becomes an exception whose message names the op and
/// what came, as in "matmul: inner dimensions differ: a is [2,3], b is [4,5]".
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace strata {

/// Base of every exception the library throws; its message names the op and what it got.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
/// Shapes, sizes or indices that do not fit the op.
class ShapeError : public Error {
 public:
  using Error::Error;
};
/// An element type that does not match (a file's, say).
class DtypeError : public Error {
 public:
  using Error::Error;
};
/// A file that cannot be opened, read or written, or whose contents are malformed.
class IoError : public Error {
 public:
  using Error::Error;
};
/// An argument outside its domain (a zero step, a negative count, a state of another kind, ...).
class ValueError : public Error {
 public:
  using Error::Error;
};

/// str("a is ", shape, ", b is ", other): the arguments streamed into one
/// string, for error messages (c10::str's job in PyTorch).
template <class... Args>
std::string str(Args&&... args) {
  std::ostringstream os;
  (os << ... << std::forward<Args>(args));
  return os.str();
}

namespace detail {
template <class... Args>
std::string cat(Args&&... args) {
  return str(std::forward<Args>(args)...);
}
}  // namespace detail

/// check<ShapeError>(cond, "op: ", ...) throws E with the concatenated message.
template <class E = Error, class... Args>
inline void check(bool cond, Args&&... args) {
  if (!cond) throw E(detail::cat(std::forward<Args>(args)...));
}

}  // namespace strata
