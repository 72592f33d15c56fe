omnid_add_plugin(gaussian SOURCES gaussian_expert.cc LIBRARIES yaml-cpp)
