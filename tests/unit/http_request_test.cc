// The metrics port's HTTP head parser (server/http/http_request.h): what it accepts and the status
// each malformed head gets.
#include "http/http_request.h"

#include <gtest/gtest.h>

namespace omnid {
namespace {

int Parse(const std::string& head, HttpRequest* r = nullptr) {
  HttpRequest local;
  std::string error;
  const int code = ParseRequestHead(head, HttpLimits{}, r ? r : &local, &error);
  if (code != 0) {
    EXPECT_FALSE(error.empty());
  }
  return code;
}

TEST(HttpRequest, ParsesMethodPathQueryAndHeaders) {
  HttpRequest r;
  ASSERT_EQ(Parse("GET /experiments/a%20b?robot=r+1&x=%3Cb%3E HTTP/1.1\r\nHost: h\r\n"
                  "Authorization:  Bearer t \r\nX-A: 1\r\nx-a: 2",
                  &r),
            0);
  EXPECT_EQ(r.method, "GET");
  EXPECT_EQ(r.path, "/experiments/a b");
  EXPECT_EQ(r.query.at("robot"), "r 1");
  EXPECT_EQ(r.query.at("x"), "<b>");
  EXPECT_EQ(r.header("authorization"), "Bearer t");
  EXPECT_EQ(r.header("x-a"), "1, 2");
  EXPECT_EQ(r.header("missing"), "");
}

TEST(HttpRequest, MalformedHeadsGetTheirStatus) {
  EXPECT_EQ(Parse("GET / HTTP/1.1"), 0);
  EXPECT_EQ(Parse("GET / HTTP/1.0\nHost: x"), 0);  // bare LF line ends are accepted
  EXPECT_EQ(Parse(""), 400);
  EXPECT_EQ(Parse("GET /"), 400);
  EXPECT_EQ(Parse("GET  / HTTP/1.1"), 400);
  EXPECT_EQ(Parse("G(T / HTTP/1.1"), 400);
  EXPECT_EQ(Parse("GET x HTTP/1.1"), 400);
  EXPECT_EQ(Parse("GET / HTTP/2"), 505);
  EXPECT_EQ(Parse("GET /%zz HTTP/1.1"), 400);
  EXPECT_EQ(Parse("GET /%00 HTTP/1.1"), 400);
  EXPECT_EQ(Parse("GET /% HTTP/1.1"), 400);
  EXPECT_EQ(Parse("GET /" + std::string(5000, 'a') + " HTTP/1.1"), 414);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nNo colon"), 400);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nX: a\rb"), 400);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nX: a\x01"), 400);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 2"), 400);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nContent-Length: -1"), 400);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nTransfer-Encoding: chunked"), 501);
  std::string many = "GET / HTTP/1.1";
  for (int i = 0; i < 70; ++i) many += "\r\nX" + std::to_string(i) + ": v";
  EXPECT_EQ(Parse(many), 431);
  EXPECT_EQ(Parse("GET / HTTP/1.1\r\nX: " + std::string(20000, 'v')), 431);
}

TEST(HttpRequest, ContentLengthIsRead) {
  HttpRequest r;
  ASSERT_EQ(Parse("POST / HTTP/1.1\r\nContent-Length: 12", &r), 0);
  EXPECT_EQ(r.content_length, 12u);
}

}  // namespace
}  // namespace omnid
