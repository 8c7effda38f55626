"""Raw pose and wrench streams to the filtered samples of the linear equation, one stage per
module (stages/), and the noise those samples carry."""
